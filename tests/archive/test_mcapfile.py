"""The bulk MCAP writer (archive/mcapfile.py) against mcap's own Writer and readers.

The same messages, metadata and attachments written by ``mcap.writer.Writer`` and by
``write_mcap`` must read back as the same records through mcap's stream reader (every
record, in order of kind), pass its CRC checks, and carry indexes that point where they
say: each chunk index at its chunk, each message index entry at a message of that log
time inside the decompressed chunk.
"""

import io
import struct

import numpy as np
import pytest
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import (Attachment, Channel, Chunk, ChunkIndex, Message, MessageIndex,
                          Metadata, Schema, Statistics)
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from taylor_npc.archive.mcapfile import CHUNK_SIZE, write_mcap
from taylor_npc.archive.runs import read_run, write_run
from taylor_npc.common.records import RunResult

SCHEMA = ("taylor_npc.Signals", "jsonschema", b'{"type": "object"}')
META = {"run": {"id": "r1", "status": "ok"}, "study": {"name": "s", "file": "s.yaml"}}
ATTACH = {"s.yaml": ("application/yaml", b"study: s\n"), "x/modelDescription.xml":
          ("application/xml", b"<fmiModelDescription/>" * 100)}


def messages(n, rng):
    times = np.arange(n, dtype=np.uint64) * 1_000_000
    data = [b'{"t":%d,"x":%r}' % (i, float(v)) for i, v in enumerate(rng.standard_normal(n))]
    return times, data


def theirs(times, data) -> bytes:
    f = io.BytesIO()
    w = Writer(f, compression=CompressionType.ZSTD)
    w.start(profile="", library="taylor-npc")
    sid = w.register_schema(*SCHEMA)
    cid = w.register_channel("/signals", "json", sid)
    for i, (t, d) in enumerate(zip(times.tolist(), data)):
        w.add_message(cid, log_time=t, publish_time=t, sequence=i, data=d)
    for name, rec in META.items():
        w.add_metadata(name, rec)
    for name, (media, blob) in ATTACH.items():
        w.add_attachment(0, 0, name, media, blob)
    w.finish()
    return f.getvalue()


def ours(times, data) -> bytes:
    f = io.BytesIO()
    write_mcap(f, SCHEMA, "/signals", "json", times, data, META, ATTACH, library="taylor-npc")
    return f.getvalue()


def record_at(blob: bytes, offset: int, kind):
    """The record of ``kind`` that starts at ``offset``, parsed by mcap's record class."""
    opcode, length = struct.unpack_from("<BQ", blob, offset)
    assert opcode == getattr(Opcode, {Chunk: "CHUNK", MessageIndex: "MESSAGE_INDEX",
                                      Message: "MESSAGE"}[kind])
    stream = ReadDataStream(io.BytesIO(blob[offset + 9:offset + 9 + length]))
    return kind.read(stream, length) if kind is Message else kind.read(stream)


def records(blob: bytes) -> dict:
    """Every record by kind, chunks opened (their messages counted as messages)."""
    out: dict = {}
    for r in StreamReader(io.BytesIO(blob), skip_magic=False, emit_chunks=False,
                          validate_crcs=True).records:
        out.setdefault(type(r), []).append(r)
    return out


@pytest.mark.parametrize("n", [1, 201, 30001])
def test_the_same_records_as_mcaps_writer(n, rng):
    times, data = messages(n, rng)
    a, b = records(theirs(times, data)), records(ours(times, data))
    for kind in (Schema, Channel, Message, Metadata, Attachment):
        assert a[kind] == b[kind], kind.__name__
    sa, sb = a[Statistics][0], b[Statistics][0]
    assert (sb.message_count, sb.chunk_count, sb.message_start_time, sb.message_end_time) == \
        (sa.message_count, sa.chunk_count, sa.message_start_time, sa.message_end_time)
    assert dict(sb.channel_message_counts) == dict(sa.channel_message_counts) == {1: n}
    if n == 30001:  # over CHUNK_SIZE: several chunks, as mcap's Writer makes them
        assert sb.chunk_count > 1


def test_the_indexes_point_at_their_records(rng):
    times, data = messages(30001, rng)
    blob = ours(times, data)
    reader = make_reader(io.BytesIO(blob), validate_crcs=True)
    summary = reader.get_summary()
    assert len(summary.chunk_indexes) > 1
    seen = 0
    for ci in summary.chunk_indexes:
        assert isinstance(ci, ChunkIndex) and ci.compression == "zstd"
        chunk = record_at(blob, ci.chunk_start_offset, Chunk)
        assert ci.chunk_length == 9 + struct.unpack_from("<Q", blob, ci.chunk_start_offset + 1)[0]
        assert len(chunk.data) == ci.compressed_size
        raw = zstandard.ZstdDecompressor().decompress(chunk.data,
                                                      max_output_size=chunk.uncompressed_size)
        assert len(raw) == ci.uncompressed_size <= CHUNK_SIZE + 200
        index = record_at(blob, ci.message_index_offsets[1], MessageIndex)
        assert index.channel_id == 1
        for log_time, offset in index.records:
            msg = record_at(raw, offset, Message)
            assert msg.log_time == log_time == times[seen]
            assert msg.sequence == seen and msg.data == data[seen]
            seen += 1
    assert seen == 30001
    assert [m.name for m in reader.iter_metadata()] == list(META)
    assert {a.name: a.data for a in reader.iter_attachments()} == {k: v for k, (_, v) in
                                                                    ATTACH.items()}


def test_a_signal_name_with_a_percent_sign_round_trips(tmp_path):
    t = np.arange(5) * 1e-3
    result = RunResult(t, {"plant.q%d": np.arange(5.0), "c%s.y": -np.arange(5.0)})
    write_run(tmp_path / "r.mcap", result, META)
    back = read_run(tmp_path / "r.mcap")
    assert np.array_equal(back.signals["plant.q%d"], np.arange(5.0))
    assert np.array_equal(back.signals["c%s.y"], -np.arange(5.0))

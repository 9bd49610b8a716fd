"""An MCAP file written at once, its messages assembled in bulk.

mcap's ``Writer.add_message`` costs several microseconds of Python per message (a
``Message`` object, its serialisation, the chunk's index and the statistics, each in
turn): for a run of 0.2 s at 1 ms, 201 messages, that was more than the co-simulation
of the run itself. Here every record is serialised by mcap's own record classes except
the messages and their indexes: their headers are one numpy array, interleaved with
the message data by C-level iterators, and each chunk's message index is one array;
metadata and attachment records are packed directly (an attachment, the same for
every run of a study, once per process).
The layout is the one mcap's ``Writer`` writes (schemas and channels at the start of
the first chunk, chunks of about 1 MiB compressed with zstd, each followed by its
message index, then metadata and attachments, and a summary with the schemas, channels,
statistics, chunk, attachment and metadata indexes and the summary offsets, CRCs as
mcap computes them), read back by ``mcap.reader`` and the JavaScript reader alike
(``tests/archive``).
"""

from __future__ import annotations

import struct
import zlib
from itertools import chain
from operator import itemgetter
from typing import BinaryIO, Mapping, Sequence

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Schema,
                          Statistics, SummaryOffset)

__all__ = ["write_mcap"]

MAGIC = b"\x89MCAP0\r\n"
CHUNK_SIZE = 1024 * 1024  # mcap's Writer default

#: opcode, record length, channel id, sequence, log time, publish time: 31 bytes, packed
_MESSAGE = np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"),
                     ("sequence", "<u4"), ("log_time", "<u8"), ("publish_time", "<u8")])
_INDEX_ENTRY = np.dtype([("log_time", "<u8"), ("offset", "<u8")])


def _record(opcode: Opcode, body: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(body)) + body


def _string(s: str) -> bytes:
    b = s.encode()
    return struct.pack("<I", len(b)) + b


def _map(d: Mapping[str, str]) -> bytes:
    body = b"".join(_string(k) + _string(v) for k, v in d.items())
    return struct.pack("<I", len(body)) + body


class _Packed:
    """A record already serialised, written as is (its index entry needs the offset)."""

    def __init__(self, data: bytes) -> None:
        self.data = data

    def write(self, out: RecordBuilder) -> None:
        out.write(self.data)


_ATTACHMENTS: dict[tuple[str, str, bytes], bytes] = {}


def _attachment(name: str, media_type: str, blob: bytes) -> bytes:
    """An Attachment record (log and create time 0), with its CRC; cached per process."""
    key = (name, media_type, blob)
    if key not in _ATTACHMENTS:
        if len(_ATTACHMENTS) > 256:  # a process runs one study at a time
            _ATTACHMENTS.clear()
        body = (struct.pack("<QQ", 0, 0) + _string(name) + _string(media_type)
                + struct.pack("<Q", len(blob)) + blob)
        _ATTACHMENTS[key] = _record(Opcode.ATTACHMENT, body + struct.pack("<I", zlib.crc32(body)))
    return _ATTACHMENTS[key]


def _message_index(channel_id: int, log_times: np.ndarray, offsets: np.ndarray) -> bytes:
    entries = np.empty(len(log_times), _INDEX_ENTRY)
    entries["log_time"], entries["offset"] = log_times, offsets
    body = entries.tobytes()
    return (struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 2 + 4 + len(body), channel_id, len(body))
            + body)


def write_mcap(f: BinaryIO, schema: tuple[str, str, bytes] | None, topic: str, encoding: str,
               log_times: np.ndarray, data: Sequence[bytes],
               metadata: Mapping[str, Mapping[str, str]],
               attachments: Mapping[str, tuple[str, bytes]], library: str) -> None:
    """Write a complete MCAP file of one channel to ``f``.

    Parameters
    ----------
    f : binary file, positioned at 0
    schema : (name, encoding, data) or None
        The channel's schema (id 1); None for a file without messages, schema or
        channel.
    topic, encoding : str
        The channel (id 1) and its message encoding.
    log_times : ndarray of uint64
        Each message's log time, also its publish time; its sequence is its index.
    data : sequence of bytes
        The messages, in order.
    metadata : mapping of name to mapping of str to str
    attachments : mapping of name to (media type, bytes)
    library : str
        The header's library field.
    """
    out = RecordBuilder()
    out.write(MAGIC)
    Header(profile="", library=library).write(out)
    chunk_indexes: list[ChunkIndex] = []
    n = len(data) if schema is not None else 0
    channels = []
    if schema is not None:
        sch = Schema(id=1, name=schema[0], encoding=schema[1], data=schema[2])
        chan = Channel(id=1, schema_id=1, topic=topic, message_encoding=encoding, metadata={})
        channels = [(sch, chan)]
    log_times = np.asarray(log_times, dtype=np.uint64)
    if n:
        lengths = np.fromiter(map(len, data), dtype=np.uint64, count=n)
        heads = np.empty(n, _MESSAGE)
        heads["opcode"] = Opcode.MESSAGE
        heads["length"] = lengths + 22
        heads["channel"] = 1
        heads["sequence"] = np.arange(n, dtype=np.uint32)
        heads["log_time"] = heads["publish_time"] = log_times
        sizes = lengths + 31
        ends = np.cumsum(sizes)
        # chunk boundaries: a chunk closes once it holds more than CHUNK_SIZE bytes
        prefix = RecordBuilder()
        for record in channels[0]:
            record.write(prefix)
        first = prefix.end()
        bounds, start = [], 0
        while start < n:
            base = int(ends[start - 1]) if start else 0
            room = CHUNK_SIZE - (len(first) if not bounds else 0)
            stop = int(np.searchsorted(ends, base + room, side="right")) + 1
            bounds.append((start, min(max(stop, start + 1), n)))
            start = bounds[-1][1]
        compressor = zstandard.ZstdCompressor(level=1)  # JSON numbers: 3x faster than level 3, no larger
        for i, (a, b) in enumerate(bounds):
            lead = first if i == 0 else b""
            head_bytes = map(itemgetter(0), struct.iter_unpack("31s", heads[a:b].tobytes()))
            records = lead + b"".join(chain.from_iterable(zip(head_bytes, data[a:b])))
            base = int(ends[a - 1]) if a else 0
            offsets = len(lead) + np.concatenate(([0], ends[a:b - 1] - base)).astype(np.uint64)
            compressed = compressor.compress(records)
            chunk = Chunk(compression="zstd", data=compressed,
                          message_start_time=int(log_times[a:b].min()),
                          message_end_time=int(log_times[a:b].max()),
                          uncompressed_crc=zlib.crc32(records), uncompressed_size=len(records))
            chunk_start = out.count
            chunk.write(out)
            chunk_length = out.count - chunk_start
            index_start = out.count
            out.write(_message_index(1, log_times[a:b], offsets))
            chunk_indexes.append(ChunkIndex(
                message_start_time=chunk.message_start_time,
                message_end_time=chunk.message_end_time, chunk_start_offset=chunk_start,
                chunk_length=chunk_length, message_index_offsets={1: index_start},
                message_index_length=out.count - index_start, compression="zstd",
                compressed_size=len(compressed), uncompressed_size=len(records)))
    metadata_indexes = []
    for name, rec in metadata.items():
        start = out.count
        out.write(_record(Opcode.METADATA, _string(name) + _map(rec)))
        metadata_indexes.append(_Packed(_record(
            Opcode.METADATA_INDEX, struct.pack("<QQ", start, out.count - start) + _string(name))))
    attachment_indexes = []
    for name, (media_type, blob) in attachments.items():
        start = out.count
        out.write(_attachment(name, media_type, bytes(blob)))
        attachment_indexes.append(_Packed(_record(
            Opcode.ATTACHMENT_INDEX, struct.pack("<QQQQQ", start, out.count - start, 0, 0, len(blob))
            + _string(name) + _string(media_type))))
    DataEnd(data_section_crc=0).write(out)

    summary_start = out.count
    summary = RecordBuilder()
    groups = []

    def group(opcode: Opcode, records: list) -> None:
        start = summary.count
        for r in records:
            r.write(summary)
        groups.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                    group_length=summary.count - start))

    stats = Statistics(
        message_count=n, schema_count=len(channels), channel_count=len(channels),
        attachment_count=len(attachments), metadata_count=len(metadata),
        chunk_count=len(chunk_indexes),
        message_start_time=int(log_times.min()) if n else 0,
        message_end_time=int(log_times.max()) if n else 0,
        channel_message_counts={1: n} if n else {})
    group(Opcode.SCHEMA, [c[0] for c in channels])
    group(Opcode.CHANNEL, [c[1] for c in channels])
    group(Opcode.STATISTICS, [stats])
    group(Opcode.CHUNK_INDEX, chunk_indexes)
    group(Opcode.ATTACHMENT_INDEX, attachment_indexes)
    group(Opcode.METADATA_INDEX, metadata_indexes)
    offsets_start = summary_start + summary.count
    for g in groups:
        g.write(summary)
    summary_data = summary.end()
    crc = zlib.crc32(summary_data)
    crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, offsets_start),
                     crc)
    out.write(summary_data)
    Footer(summary_start=summary_start, summary_offset_start=offsets_start,
           summary_crc=crc).write(out)
    out.write(MAGIC)
    f.write(out.end())

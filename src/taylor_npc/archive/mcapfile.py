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
from dataclasses import dataclass
from typing import BinaryIO, Mapping, Sequence

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import Channel, Header, Schema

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


@dataclass
class MessageRecords:
    """Message records serialised back to back: ``blob`` holds each record (its header
    and data), record ``i`` ending at ``ends[i]``; made by :func:`message_records` or
    by :func:`taylor_npc.archive.messages.json_messages`."""

    blob: bytes | bytearray
    ends: np.ndarray


def message_records(log_times: np.ndarray, data: Sequence[bytes], channel: int = 1
                    ) -> MessageRecords:
    """The Message records of ``data`` on ``channel``: log and publish time
    ``log_times``, sequence the index. The headers are one numpy array, interleaved
    with the data by C-level iterators."""
    n = len(data)
    lengths = np.fromiter(map(len, data), dtype=np.uint64, count=n)
    heads = np.empty(n, _MESSAGE)
    heads["opcode"] = Opcode.MESSAGE
    heads["length"] = lengths + 22
    heads["channel"] = channel
    heads["sequence"] = np.arange(n, dtype=np.uint32)
    heads["log_time"] = heads["publish_time"] = np.asarray(log_times, dtype=np.uint64)
    head_bytes = map(itemgetter(0), struct.iter_unpack("31s", heads.tobytes()))
    return MessageRecords(b"".join(chain.from_iterable(zip(head_bytes, data))),
                          np.cumsum(lengths + 31))


class _Fixed:
    """What every file of one channel layout starts with, and its summary's schema and
    channel groups: the same bytes for every run of a study, serialised once."""

    def __init__(self, schema: tuple[str, str, bytes] | None, topic: str, encoding: str,
                 library: str) -> None:
        head = RecordBuilder()
        head.write(MAGIC)
        Header(profile="", library=library).write(head)
        self.head = head.end()
        self.first = self.schemas = self.channels = b""
        if schema is not None:
            sch = Schema(id=1, name=schema[0], encoding=schema[1], data=schema[2])
            chan = Channel(id=1, schema_id=1, topic=topic, message_encoding=encoding,
                           metadata={})
            parts = []
            for record in (sch, chan):
                out = RecordBuilder()
                record.write(out)
                parts.append(out.end())
            self.schemas, self.channels = parts
            self.first = self.schemas + self.channels  # at the start of the first chunk


_FIXED: dict[tuple, _Fixed] = {}
_METADATA: dict[tuple, bytes] = {}


def _fixed(schema: tuple[str, str, bytes] | None, topic: str, encoding: str,
           library: str) -> _Fixed:
    key = (schema, topic, encoding, library)
    found = _FIXED.get(key)
    if found is None:
        if len(_FIXED) > 64:
            _FIXED.clear()
        found = _FIXED[key] = _Fixed(schema, topic, encoding, library)
    return found


def _metadata(name: str, rec: Mapping[str, str]) -> bytes:
    """A Metadata record; cached per process by content (a study's record and its
    provenance are the same for each of its runs, only the ``run`` record is new)."""
    key = (name, tuple(rec.items()))
    found = _METADATA.get(key)
    if found is None:
        if len(_METADATA) > 256:
            _METADATA.clear()
        found = _METADATA[key] = _record(Opcode.METADATA, _string(name) + _map(rec))
    return found


#: the DataEnd record; its data section CRC 0 (not computed), as mcap's Writer writes it
_DATA_END = _record(Opcode.DATA_END, struct.pack("<I", 0))


def _u64(*values: int) -> bytes:
    return struct.pack(f"<{len(values)}Q", *values)


def write_mcap(f: BinaryIO, schema: tuple[str, str, bytes] | None, topic: str, encoding: str,
               log_times: np.ndarray, data: Sequence[bytes] | MessageRecords,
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
    data : sequence of bytes, or MessageRecords
        The messages, in order, or their records already serialised (channel 1, the
        times ``log_times``, see :func:`message_records`).
    metadata : mapping of name to mapping of str to str
    attachments : mapping of name to (media type, bytes)
    library : str
        The header's library field.
    """
    fixed = _fixed(schema, topic, encoding, library)
    parts: list = [fixed.head]
    pos = len(fixed.head)
    chunk_indexes: list[bytes] = []
    log_times = np.asarray(log_times, dtype=np.uint64)
    if schema is None:
        n = 0
    else:
        n = len(data.ends) if isinstance(data, MessageRecords) else len(data)
    if n:
        recs = data if isinstance(data, MessageRecords) else message_records(log_times, data)
        ends, blob = recs.ends, memoryview(recs.blob)
        # chunk boundaries: a chunk closes once it holds more than CHUNK_SIZE bytes
        first = fixed.first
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
            base = int(ends[a - 1]) if a else 0
            records = lead + blob[base:int(ends[b - 1])]
            offsets = len(lead) + np.concatenate(([0], ends[a:b - 1] - base)).astype(np.uint64)
            compressed = compressor.compress(records)
            t_start, t_end = int(log_times[a:b].min()), int(log_times[a:b].max())
            # a Chunk record as mcap's Chunk.write lays it out
            chunk = (_u64(t_start, t_end, len(records))
                     + struct.pack("<I", zlib.crc32(records)) + _string("zstd")
                     + _u64(len(compressed)))
            chunk_start = pos
            parts += [struct.pack("<BQ", Opcode.CHUNK, len(chunk) + len(compressed)), chunk,
                      compressed]
            pos += 9 + len(chunk) + len(compressed)
            index = _message_index(1, log_times[a:b], offsets)
            parts.append(index)
            # a ChunkIndex record as mcap's ChunkIndex.write lays it out
            chunk_indexes.append(_record(Opcode.CHUNK_INDEX, (
                struct.pack("<QQQQIHQQ", t_start, t_end, chunk_start, pos - chunk_start, 10, 1,
                            pos, len(index))
                + _string("zstd") + _u64(len(compressed), len(records)))))
            pos += len(index)
    metadata_indexes = []
    for name, rec in metadata.items():
        record = _metadata(name, rec)
        parts.append(record)
        metadata_indexes.append(_record(Opcode.METADATA_INDEX,
                                        _u64(pos, len(record)) + _string(name)))
        pos += len(record)
    attachment_indexes = []
    for name, (media_type, blob_) in attachments.items():
        record = _attachment(name, media_type, bytes(blob_))
        parts.append(record)
        attachment_indexes.append(_record(
            Opcode.ATTACHMENT_INDEX, _u64(pos, len(record), 0, 0, len(blob_))
            + _string(name) + _string(media_type)))
        pos += len(record)
    parts.append(_DATA_END)
    pos += len(_DATA_END)

    # the summary: each group of records, then the offset of each group (six groups,
    # empty ones too, as mcap's Writer writes them), then the footer
    summary_start = pos
    counts = struct.pack("<HQ", 1, n) if n else b""  # the channel's message count
    stats = _record(Opcode.STATISTICS, struct.pack(
        "<QHIIIIQQI", n, int(schema is not None), int(schema is not None), len(attachments),
        len(metadata), len(chunk_indexes), int(log_times.min()) if n else 0,
        int(log_times.max()) if n else 0, len(counts)) + counts)
    groups = [(Opcode.SCHEMA, fixed.schemas), (Opcode.CHANNEL, fixed.channels),
              (Opcode.STATISTICS, stats), (Opcode.CHUNK_INDEX, b"".join(chunk_indexes)),
              (Opcode.ATTACHMENT_INDEX, b"".join(attachment_indexes)),
              (Opcode.METADATA_INDEX, b"".join(metadata_indexes))]
    offsets, at = [], summary_start
    for opcode, data in groups:
        offsets.append(_record(Opcode.SUMMARY_OFFSET, struct.pack("<BQQ", opcode, at, len(data))))
        at += len(data)
    offsets_start = at
    summary_data = b"".join([data for _, data in groups] + offsets)
    crc = zlib.crc32(summary_data)
    crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, offsets_start),
                     crc)
    footer = _record(Opcode.FOOTER, struct.pack("<QQI", summary_start, offsets_start, crc))
    parts += [summary_data, footer, MAGIC]
    f.write(b"".join(parts))

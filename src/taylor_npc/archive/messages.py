"""A run's JSON messages as MCAP Message records, assembled in C where it is built.

A short run's file holds 201 messages of 19 values each; joining the values (formatted
by orjson in one call) with the JSON between them and a record header per message
cost about 0.3 ms in Python (a ``bytes`` object per value, a ``%`` over them all, a
split, a join), more than formatting the values themselves. ``messages.c``, built by
``setup.py`` as the optional extension ``taylor_npc.archive._messages`` (a plain C
library loaded with ctypes, like the master's kernel), writes the records straight
into one buffer. Where it is not built (no C compiler at install time) the same bytes
come from :func:`python_json_messages`; ``tests/archive/test_messages.py`` compares the
two. Nothing is printed: the files are the same either way, only slower to write.
"""

from __future__ import annotations

import ctypes
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from ..common.extensions import built_extension
from .mcapfile import MessageRecords, message_records

__all__ = ["LIBRARY_ENV", "json_messages", "c_json_messages", "python_json_messages",
           "library"]

#: ``NPC_MESSAGES_ABI`` of the messages.c this module was written for.
ABI = 1
#: Environment variable naming the library to load instead of the built extension (an
#: empty or missing file: none, the Python path; how the fallback is tested).
LIBRARY_ENV = "TAYLOR_NPC_MESSAGES_LIB"

_LOADED: dict[str | None, ctypes.CDLL | None] = {}


def _open() -> ctypes.CDLL | None:
    env = os.environ.get(LIBRARY_ENV)
    if env is not None:
        candidates = [Path(env)]
    else:
        found = built_extension(__file__, "_messages")
        candidates = [found] if found is not None else []
    for path in candidates:
        if not path.is_file():
            continue
        try:
            lib = ctypes.CDLL(str(path))
            lib.npc_messages_abi.restype = ctypes.c_int
            if lib.npc_messages_abi() != ABI:  # an editable install not rebuilt
                return None
            f = lib.npc_json_messages
        except (OSError, AttributeError):
            return None
        f.restype = ctypes.c_int64
        f.argtypes = [ctypes.c_void_p, ctypes.c_int64, ctypes.c_int64, ctypes.c_int64,
                      ctypes.c_char_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int64,
                      ctypes.c_void_p, ctypes.c_int64, ctypes.c_void_p]
        return lib
    return None


def library() -> ctypes.CDLL | None:
    """The compiled assembler, loaded once per process (and :data:`LIBRARY_ENV`); None
    where it is not built."""
    key = os.environ.get(LIBRARY_ENV)
    if key not in _LOADED:
        _LOADED[key] = _open()
    return _LOADED[key]


def _check(values: bytes, n_rows: int, fragments: Sequence[bytes]) -> None:
    if not (values.startswith(b"[") and values.endswith(b"]")):
        raise ValueError("values must be one JSON array")
    if n_rows < 1 or len(fragments) < 2:
        raise ValueError("a message needs at least one row and one value")


def python_json_messages(values: bytes, n_rows: int, fragments: Sequence[bytes],
                         log_times: np.ndarray, channel: int = 1) -> MessageRecords:
    """The records of :func:`json_messages`, in Python: the fallback, and the reference
    the compiled one is tested against."""
    _check(values, n_rows, fragments)
    n_cols = len(fragments) - 1
    items = values[1:-1].split(b",")
    if len(items) != n_rows * n_cols or not all(items):
        raise ValueError(f"{len(items)} values for {n_rows} rows of {n_cols}")
    # one ``%`` over every value of the run: the fragments joined by %b slots, repeated
    # once per row, with a newline (which JSON text never holds unescaped) between rows
    template = b"%b".join(f.replace(b"%", b"%%") for f in fragments) + b"\n"
    data = ((template * n_rows) % tuple(items)).split(b"\n")[:n_rows]
    return message_records(log_times, data, channel)


#: (fragments, their bytes back to back, the end of each): the last layout's, the one
#: every run of a study has
_JOINED: tuple[tuple[bytes, ...], bytes, np.ndarray] | None = None


def _joined(fragments: Sequence[bytes]) -> tuple[bytes, np.ndarray]:
    global _JOINED
    key = tuple(fragments)
    last = _JOINED
    if last is None or last[0] != key:
        ends = np.cumsum([len(f) for f in key], dtype=np.int64)
        last = _JOINED = (key, b"".join(key), ends)
    return last[1], last[2]


def c_json_messages(lib: ctypes.CDLL, values: bytes, n_rows: int, fragments: Sequence[bytes],
                    log_times: np.ndarray, channel: int = 1) -> MessageRecords:
    """The records of :func:`json_messages` by the compiled assembler ``lib``."""
    _check(values, n_rows, fragments)
    n_cols = len(fragments) - 1
    n_values = n_rows * n_cols
    frags, frag_ends = _joined(fragments)
    times = np.ascontiguousarray(log_times, dtype=np.uint64)
    if times.shape != (n_rows,):
        raise ValueError(f"{times.size} log times for {n_rows} rows")
    # exactly the size the records take when ``values`` holds n_values values
    cap = (len(values) - 2 - (n_values - 1)) + n_rows * (31 + len(frags))
    out = bytearray(max(cap, 1))
    ends = np.empty(n_rows, dtype=np.uint64)
    start = ctypes.cast(ctypes.c_char_p(values), ctypes.c_void_p).value + 1
    buf = (ctypes.c_char * len(out)).from_buffer(out)
    got = lib.npc_json_messages(start, len(values) - 2, n_rows, n_cols, frags,
                                frag_ends.ctypes.data, times.ctypes.data, channel,
                                ctypes.addressof(buf), cap, ends.ctypes.data)
    del buf  # the bytearray may be resized again only without an export
    if got != cap:
        raise ValueError(f"the values are not {n_rows} rows of {n_cols} (code {got})")
    return MessageRecords(out, ends)


def json_messages(values: bytes, n_rows: int, fragments: Sequence[bytes],
                  log_times: np.ndarray, channel: int = 1) -> MessageRecords:
    """The Message records of ``n_rows`` JSON messages, back to back.

    Parameters
    ----------
    values : bytes
        A JSON array of ``n_rows * (len(fragments) - 1)`` numbers (or nulls), row after
        row, as orjson writes it: no spaces.
    n_rows : int
    fragments : sequence of bytes
        The JSON before each value of a message and, last, after its last value.
    log_times : ndarray of uint64
        Each message's log and publish time; its sequence is its row.
    channel : int

    Returns
    -------
    MessageRecords
    """
    lib = library()
    if lib is None:
        return python_json_messages(values, n_rows, fragments, log_times, channel)
    return c_json_messages(lib, values, n_rows, fragments, log_times, channel)

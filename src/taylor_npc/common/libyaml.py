"""PyYAML's own libyaml, driven from C, for the loader of study and system files.

:mod:`taylor_npc.common.yaml_marks` builds each document from libyaml's events. Read
through PyYAML's ``CParser``, each event is a Python object with two marks, about 1.3
us per event: three quarters of the loader's time on a generated study, and 2 s or more
before an 11 MB file reaches the value limit. Two helpers in C (the optional extension
``taylor_npc.common._libyaml``) run the same libyaml instead:

- :func:`count` (``libyaml_count.c``) counts the values and the nesting of a whole file
  as the builder counts them, with no Python object per event (about 0.2 us per event),
  and reports the first limit crossed and its line. The loader runs it first on a file of
  :data:`PRECOUNT_BYTES` or more, so that a file over a limit is refused at C's speed.
  It stops, leaving the verdict to the builder, at the first event where the builder
  could refuse something else or count otherwise; so a limit it reports is the
  builder's own message at the builder's own line.
- :func:`events` (``libyaml_events.c``) hands the builder libyaml's events as plain
  tuples ``(kind, line, value, tag, anchor, plain)``, a batch at a time (about 0.15 us
  per event).

libyaml is not linked but borrowed: the functions come from PyYAML's C extension
(``yaml._yaml``), which exports them, so that both helpers read exactly the events that
PyYAML's C parser would. Without that extension, without the compiled helpers (no
``yaml.h`` when the package was installed), or with a libyaml of another series than
the header they were built with, :func:`available` is False and the loader reads
``CParser``'s events and checks the limits alone.
"""

from __future__ import annotations

import ctypes
import itertools
from typing import Iterator

from .extensions import built_extension

__all__ = ["PRECOUNT_BYTES", "available", "count", "first_broken_limit", "events",
           "SCALAR", "MAPPING_START", "SEQUENCE_START", "MAPPING_END", "SEQUENCE_END",
           "ALIAS", "DOCUMENT_START", "STREAM_END", "ERROR"]

#: Files at least this large are counted first. Below it the builder reaches any limit
#: in well under a second (at most about 2 events per byte): the count would only add
#: time. An alias counts the values of what it names, so a small file crosses the value
#: limit after few events.
PRECOUNT_BYTES = 256 * 1024

#: ``NPC_LIBYAML_ABI`` of the libyaml_bridge.h this module was written for.
ABI = 2

# The kinds of event of :func:`events` (libyaml_events.c NPC_EV_*).
SCALAR, MAPPING_START, SEQUENCE_START, MAPPING_END, SEQUENCE_END = 1, 2, 3, 4, 5
ALIAS, DOCUMENT_START, STREAM_END, ERROR = 6, 7, 8, 9

#: Events handed over per call of the C reader.
BATCH = 4096

_WITHIN, _TOO_MANY, _TOO_DEEP, _TOO_DEEP_ALIAS = 0, 1, 2, 3
#: Limit crossed -> the builder's name for it (see yaml_marks._limit_message).
_BROKEN = {_TOO_MANY: "values", _TOO_DEEP: "depth", _TOO_DEEP_ALIAS: "alias depth"}


class _LibYaml(ctypes.Structure):
    # npc_libyaml of libyaml_bridge.h
    _fields_ = [(name, ctypes.c_void_p) for name in (
        "parser_initialize", "parser_delete", "set_input_string", "set_encoding", "parse",
        "event_delete")]


_STATE: dict[str, object] = {}


def _bind() -> tuple[ctypes.PyDLL, _LibYaml] | None:
    try:
        import yaml._yaml as cyaml
    except ImportError:
        return None
    path = built_extension(__file__, "_libyaml")
    if path is None:
        return None
    try:
        # PyDLL: the event reader makes Python objects, so its calls hold the GIL (the
        # count makes none, but is short)
        lib = ctypes.PyDLL(str(path))
        lib.npc_libyaml_abi.restype = ctypes.c_int
        if lib.npc_libyaml_abi() != ABI:
            return None
        # The functions of PyYAML's own libyaml (already loaded: dlopen returns it).
        theirs = ctypes.CDLL(cyaml.__file__)
        major, minor, patch = ctypes.c_int(), ctypes.c_int(), ctypes.c_int()
        theirs.yaml_get_version(ctypes.byref(major), ctypes.byref(minor), ctypes.byref(patch))
        if (major.value, minor.value) != (0, 2):  # the series of the header built against
            return None
        table = _LibYaml(*(ctypes.cast(getattr(theirs, "yaml_" + name), ctypes.c_void_p)
                           for name in ("parser_initialize", "parser_delete",
                                        "parser_set_input_string", "parser_set_encoding",
                                        "parser_parse", "event_delete")))
        lib.npc_yaml_count.argtypes = [ctypes.POINTER(_LibYaml), ctypes.c_char_p,
                                       ctypes.c_size_t, ctypes.c_longlong, ctypes.c_int,
                                       ctypes.POINTER(ctypes.c_longlong)]
        lib.npc_yaml_count.restype = ctypes.c_int
        lib.npc_yaml_events_open.argtypes = [ctypes.POINTER(_LibYaml), ctypes.py_object]
        lib.npc_yaml_events_open.restype = ctypes.c_void_p
        lib.npc_yaml_events_next.argtypes = [ctypes.c_void_p, ctypes.py_object, ctypes.c_int]
        lib.npc_yaml_events_next.restype = ctypes.c_int
        lib.npc_yaml_events_close.argtypes = [ctypes.c_void_p]
        lib.npc_yaml_events_close.restype = None
    except (OSError, AttributeError):
        return None
    return lib, table


def _bound() -> tuple[ctypes.PyDLL, _LibYaml] | None:
    if "bound" not in _STATE:
        _STATE["bound"] = _bind()
    return _STATE["bound"]  # type: ignore[return-value]


def available() -> bool:
    """Whether the helpers run here (the extension is built and PyYAML has libyaml)."""
    return _bound() is not None


def first_broken_limit(text: str, max_nodes: int, max_depth: int) -> tuple[str, int] | None:
    """The first limit the document breaks, by libyaml's count, and the line where.

    Parameters
    ----------
    text : str
        The whole file.
    max_nodes, max_depth : int
        The limits (values, aliases expanded; nesting).

    Returns
    -------
    (str, int) or None
        ``("values" | "depth" | "alias depth", line)``; None when no limit is broken,
        when the count stopped where the builder must decide (a syntax error, a tag it
        refuses, a merge of a scalar, ...) or when it cannot run here.
    """
    code, line = count(text, max_nodes, max_depth)
    broken = _BROKEN.get(code)
    return None if broken is None else (broken, line)


def count(text: str, max_nodes: int, max_depth: int) -> tuple[int, int]:
    """The count's own verdict: ``(code, line)``, code 0 (read whole, within every
    limit), 1 (values), 2 (depth), 3 (depth after aliases), -1 (stopped where the builder
    must decide, or not available here), -2 (out of memory). For the tests."""
    bound = _bound()
    if bound is None:
        return -1, 1
    lib, table = bound
    try:
        data = text.encode("utf-8")
    except UnicodeEncodeError:  # a lone surrogate (from argv): the builder's parser says so
        return -1, 1
    line = ctypes.c_longlong(0)
    code = lib.npc_yaml_count(ctypes.byref(table), data, len(data), max_nodes, max_depth,
                              ctypes.byref(line))
    return code, line.value


def events(text: str) -> Iterator[tuple] | None:
    """libyaml's events of ``text`` as ``(kind, line, value, tag, anchor, plain)``.

    ``kind`` is one of the constants of this module; a syntax error is one last event
    of kind :data:`ERROR` (``value``: libyaml's problem, ``line``: where). Stream start
    and document end are left out. None when the reader cannot run here (then read
    ``CParser``'s events), or for a text that is not UTF-8 encodable.
    """
    bound = _bound()
    if bound is None:
        return None
    try:
        data = text.encode("utf-8")
    except UnicodeEncodeError:
        return None
    lib, table = bound
    handle = lib.npc_yaml_events_open(ctypes.byref(table), data)
    if not handle:
        raise MemoryError("libyaml: cannot start a parser")
    return _Events(lib, handle)


class _Events:
    """An iterator over the events, a batch per call of the C reader (``__next__`` is
    a C-level chain over the batches); ``close`` frees libyaml's parser."""

    def __init__(self, lib: ctypes.PyDLL, handle: int) -> None:
        self._lib, self._handle = lib, handle
        self._it = itertools.chain.from_iterable(self._batches())
        self.__next__ = self._it.__next__

    def __iter__(self) -> Iterator[tuple]:
        return self._it

    def _batches(self) -> Iterator[list[tuple]]:
        while self._handle:
            batch: list[tuple] = []
            ended = self._lib.npc_yaml_events_next(self._handle, batch, BATCH)
            yield batch
            if ended:
                self.close()

    def close(self) -> None:
        if self._handle:
            self._lib.npc_yaml_events_close(self._handle)
            self._handle = 0

    def __del__(self) -> None:
        self.close()

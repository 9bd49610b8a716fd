"""The limits of a large YAML file counted by libyaml before the document is built.

:mod:`taylor_npc.common.yaml_marks` checks its limits while it builds the document from
the parser's events, but in Python each event costs about 1.3 us before anything is
built: an 11 MB generated file crosses the value limit only after 2 s or more. For a
file of :data:`PRECOUNT_BYTES` or more, :func:`first_broken_limit` first runs libyaml's
parser over the text in C (``yaml_limits.c``, about 0.25 us per event, no Python
objects), counting as the builder counts, and reports the first limit crossed with its
line: the builder's own message at the builder's own line, since the count stops (and
leaves the verdict to the builder) at the first event where the two could differ.

libyaml is not linked but borrowed: the functions come from PyYAML's C extension
(``yaml._yaml``), which exports them, so that the count reads exactly the events
PyYAML's C parser gives the builder. Without that extension, without the compiled
library, or with a libyaml of another series than the header it was built with, there
is no count and the builder alone checks the limits (still while parsing, at Python's
speed).
"""

from __future__ import annotations

import ctypes
import importlib.machinery
from pathlib import Path

__all__ = ["PRECOUNT_BYTES", "first_broken_limit", "count", "available"]

#: Files at least this large are counted first. Below it the builder reaches any limit
#: in well under a second (at most about 2 events per byte): the count would only add
#: time. An alias counts the values of what it names, so a small file crosses the value
#: limit after few events.
PRECOUNT_BYTES = 256 * 1024

#: ``NPC_YAML_LIMITS_ABI`` of the yaml_limits.c this module was written for.
ABI = 1
_WITHIN, _TOO_MANY, _TOO_DEEP, _TOO_DEEP_ALIAS = 0, 1, 2, 3

#: Limit crossed -> the builder's name for it (see yaml_marks.limit_message).
_BROKEN = {_TOO_MANY: "values", _TOO_DEEP: "depth", _TOO_DEEP_ALIAS: "alias depth"}


class _LibYaml(ctypes.Structure):
    _fields_ = [(name, ctypes.c_void_p) for name in (
        "parser_initialize", "parser_delete", "set_input_string", "set_encoding", "parse",
        "event_delete")]


_STATE: dict[str, object] = {}


def _bind() -> tuple[ctypes.CDLL, _LibYaml] | None:
    try:
        import yaml._yaml as cyaml
    except ImportError:
        return None
    here = Path(__file__).resolve().parent
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        path = here / f"_yaml_limits{suffix}"
        if path.is_file():
            break
    else:
        return None
    try:
        lib = ctypes.CDLL(str(path))  # releases the GIL for the count
        lib.npc_yaml_limits_abi.restype = ctypes.c_int
        if lib.npc_yaml_limits_abi() != ABI:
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
        lib.npc_yaml_limits.argtypes = [ctypes.POINTER(_LibYaml), ctypes.c_char_p,
                                        ctypes.c_size_t, ctypes.c_longlong, ctypes.c_int,
                                        ctypes.POINTER(ctypes.c_longlong)]
        lib.npc_yaml_limits.restype = ctypes.c_int
    except (OSError, AttributeError):
        return None
    return lib, table


def _bound() -> tuple[ctypes.CDLL, _LibYaml] | None:
    if "bound" not in _STATE:
        _STATE["bound"] = _bind()
    return _STATE["bound"]  # type: ignore[return-value]


def available() -> bool:
    """Whether the count runs here (the library is built and PyYAML has libyaml)."""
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
        when the count stopped where the builder must decide (a syntax error, a tag,
        a merge, ...) or when it cannot run here.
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
    code = lib.npc_yaml_limits(ctypes.byref(table), data, len(data), max_nodes, max_depth,
                               ctypes.byref(line))
    return code, line.value

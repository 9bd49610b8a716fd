"""YAML with line marks: the loader under system files, study files and ``--set`` values.

Every key and value keeps its line, so that a message can say ``FILE:LINE: key.path:
what is wrong``; duplicate keys, which plain PyYAML silently overwrites, are reported.

The document is built in one pass over the parser's events, in time linear in the size
of the file: libyaml's where PyYAML was built with it (read by the C event reader of
:mod:`taylor_npc.common.libyaml` where that is built, else through PyYAML's CParser),
else PyYAML's pure-Python parser's. All give the same events with the same lines, and
the builder here is the same for all, so all give the same data, marks and messages; a
syntax error found by libyaml is read again by the pure-Python parser, whose message is
the one reported. The limits of :data:`MAX_BYTES`, :data:`MAX_DEPTH` and
:data:`MAX_NODES` are checked while the events come, so a file that breaks one is
refused at the event that breaks it, before the rest of the file is parsed; a file of
:data:`taylor_npc.common.libyaml.PRECOUNT_BYTES` or more is first counted in C, so that
one over a limit is refused at C's speed with the same message.

Scalars are read by one resolver (:func:`resolve_scalar`) in every file and in every
``--set`` value: numbers by the YAML 1.2 core schema (``1e-12``, ``.5`` and ``-1.5E+3``
are floats, ``012`` is the integer 12, ``0x1f`` and ``0o17`` are integers), null as
``null``, ``~`` or nothing, booleans as PyYAML has always read them (``true``/``false``,
also ``yes``/``no`` and ``on``/``off``). Any other plain scalar is a string. Tags other
than ``!!str``, ``!!int``, ``!!float``, ``!!bool``, ``!!null``, ``!!seq`` and ``!!map``
are refused.
"""

from __future__ import annotations

import contextlib
import gc
import math
import re
from typing import Any, Callable, Iterator

import yaml
from yaml.parser import Parser as _PyParserBase
from yaml.reader import Reader as _PyReader
from yaml.scanner import Scanner as _PyScanner

from . import libyaml
from .libyaml import (ALIAS, DOCUMENT_START, ERROR, MAPPING_END, MAPPING_START, SCALAR,
                      SEQUENCE_END, SEQUENCE_START, STREAM_END)
from .files import FileTooLarge, NotARegularFile, read_regular

__all__ = ["YamlFileError", "Marks", "load_yaml_with_marks", "read_yaml_text", "format_path",
           "resolve_scalar", "parse_yaml_value", "MAX_BYTES", "MAX_DEPTH", "MAX_NODES",
           "first_nonfinite", "HAVE_LIBYAML"]

# Limits of an input file, checked while it is read: a study or system file is written
# by hand or by a script, so these are far above any real one (a 10^5-case list design
# of four parameters is about 900,000 values) and far below what takes more than a few
# seconds or a few hundred MB to read.
MAX_BYTES = 16 * 1024 * 1024  # size of the file
MAX_DEPTH = 100  # nesting of mappings and lists
MAX_NODES = 1_000_000  # values built, keys included, counting every use of an alias

#: Whether PyYAML has its C parser here; without it the pure-Python parser reads files.
HAVE_LIBYAML: bool = bool(getattr(yaml, "__with_libyaml__", False))


class YamlFileError(ValueError):
    """An input file that cannot be used; ``errors`` holds one line per problem."""

    def __init__(self, errors: list[str]) -> None:
        super().__init__("\n".join(errors))
        self.errors = errors


Path_ = tuple  # a key path: tuple of str keys and int indices


class Marks:
    """Line numbers (1-based) of every key and value of a loaded document.

    The lines are kept beside the document's own mappings and lists (one list of line
    numbers per container, in its order), not under a path per value: a generated file
    of 10^6 values would otherwise build 10^6 path tuples that only an error message
    ever looks at. A path is looked up by walking the document, so a path through an
    alias (``*name``) finds the lines where the aliased value is written, and a key
    brought in by a merge (``<<``) the line of that key in the merged mapping.

    Attributes
    ----------
    first_nonfinite : tuple or None
        Path of the first value that is a NaN or an infinity (``.nan``, ``1e999``), in
        the order of the file; None when there is none.
    """

    def __init__(self, root: Any = None, root_line: int = 1,
                 lines: dict[int, tuple[Any, list[int]]] | None = None) -> None:
        self._root = root
        self._root_line = root_line
        # id(container) -> (container, lines): a list's value lines; a mapping's key and
        # value lines, alternating, in the mapping's order
        self._lines = lines if lines is not None else {}
        self._index: dict[int, dict[Any, int]] = {}  # id(mapping) -> key -> position
        self.first_nonfinite: Path_ | None = None

    def _entry(self, container: Any) -> list[int] | None:
        entry = self._lines.get(id(container))
        return entry[1] if entry is not None and entry[0] is container else None

    def line(self, path: Path_, of_key: bool = False) -> int:
        """Line of the value at ``path`` (or of its key), falling back to the parent."""
        node, line = self._root, self._root_line
        last = len(path) - 1
        for i, p in enumerate(path):
            lines = self._entry(node)
            if lines is None:
                return line
            if type(node) is dict:
                try:
                    found = p in node
                except TypeError:  # an unhashable path element: not a key of this file
                    return line
                if not found:
                    return line
                index = self._index.get(id(node))
                if index is None:
                    index = self._index[id(node)] = {k: j for j, k in enumerate(node)}
                j = 2 * index.get(p, len(lines))
                if j + 1 >= len(lines):  # a key added to the document after it was read
                    return line
                line = lines[j] if of_key and i == last else lines[j + 1]
            elif type(node) is list and type(p) is int and 0 <= p < len(lines):
                line = lines[p]
            else:
                return line
            node = node[p]
        return line

    def table(self) -> dict[Path_, tuple[int | None, int]]:
        """Every path of the document -> (line of its key or None, line of its value);
        for tests and for reading, it expands every alias."""
        out: dict[Path_, tuple[int | None, int]] = {(): (None, self._root_line)}
        todo: list[tuple[Any, Path_]] = [(self._root, ())]
        while todo:
            node, path = todo.pop()
            lines = self._entry(node)
            if lines is None:
                continue
            if type(node) is dict:
                for j, (k, v) in enumerate(node.items()):
                    out[path + (k,)] = (lines[2 * j], lines[2 * j + 1])
                    todo.append((v, path + (k,)))
            elif type(node) is list:
                for j, v in enumerate(node):
                    out[path + (j,)] = (None, lines[j])
                    todo.append((v, path + (j,)))
        return out


@contextlib.contextmanager
def gc_paused() -> Iterator[None]:
    """Hold off the cyclic garbage collector (reference counting still frees memory).

    Reading and validating a generated study builds about a million small objects that
    all stay alive; each full collection walks all of them, which makes the time taken
    grow faster than the file. Nothing built here makes a reference cycle.
    """
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


# --- Scalars ------------------------------------------------------------------------------

TAG = "tag:yaml.org,2002:"
# YAML 1.2 core schema: an integer [-+]?[0-9]+ (group 1 and 2 unmatched), else a float
# [-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?, in one regular expression.
_NUMBER = re.compile(r"[-+]?(?:[0-9]+(\.[0-9]*)?|(\.)[0-9]+)([eE][-+]?[0-9]+)?")
_INT_OCT = re.compile(r"0o[0-7]+")
_INT_HEX = re.compile(r"0x[0-9a-fA-F]+")
_SPECIAL_FLOAT = {f"{s}.{w}": v for s, sign in (("", 1.0), ("+", 1.0), ("-", -1.0))
                  for w, v in (("inf", sign * math.inf), ("Inf", sign * math.inf),
                               ("INF", sign * math.inf))}
_SPECIAL_FLOAT.update({".nan": math.nan, ".NaN": math.nan, ".NAN": math.nan})
_BOOL = {w: True for w in ("true", "True", "TRUE", "yes", "Yes", "YES", "on", "On", "ON")}
_BOOL.update({w: False for w in ("false", "False", "FALSE", "no", "No", "NO", "off", "Off", "OFF")})
_NULL = ("", "~", "null", "Null", "NULL")
_NUMBER_START = frozenset("-+.0123456789")
_WORD_START = frozenset("tTfFyYnNoO~")


def _number(text: str) -> int | float | None:
    m = _NUMBER.fullmatch(text)
    if m is not None:
        if m.lastindex is None:
            return int(text)  # ValueError past 4300 digits, reported by the caller
        return float(text)
    if text in _SPECIAL_FLOAT:
        return _SPECIAL_FLOAT[text]
    if _INT_OCT.fullmatch(text):
        return int(text[2:], 8)
    if _INT_HEX.fullmatch(text):
        return int(text[2:], 16)
    return None


def resolve_scalar(text: str) -> Any:
    """The value of a plain (unquoted, untagged) YAML scalar.

    The one resolver of study files, system files and ``--set`` values: numbers by the
    YAML 1.2 core schema, so ``1e-12`` is a float (YAML 1.1 reads it as a string);
    booleans ``true``/``false`` (also ``yes``/``no``, ``on``/``off``, as PyYAML reads
    them); null as ``null``, ``~`` or nothing; anything else a string.

    Raises
    ------
    ValueError
        For an integer of more than 4300 digits (Python's limit on ``int(str)``).
    """
    if not text:
        return None
    c = text[0]
    if c in _NUMBER_START:
        n = _number(text)
        if n is not None:
            return n
    elif c in _WORD_START:
        if text in _BOOL:
            return _BOOL[text]
        if text in _NULL:
            return None
    return text


def _tagged(tag: str, text: str) -> Any:
    """A scalar with an explicit tag; ValueError with the problem if it cannot be read."""
    if tag == TAG + "str" or tag == "!":
        return text
    if tag == TAG + "int":
        n = _number(text)
        if isinstance(n, int):
            return n
        raise ValueError(f"{text!r} is not an integer (tag !!int)")
    if tag == TAG + "float":
        n = _number(text)
        if n is not None:
            return float(n)
        raise ValueError(f"{text!r} is not a number (tag !!float)")
    if tag == TAG + "bool":
        if text in _BOOL:
            return _BOOL[text]
        raise ValueError(f"{text!r} is not a boolean (tag !!bool)")
    if tag == TAG + "null":
        if text in _NULL:
            return None
        raise ValueError(f"{text!r} is not null (tag !!null)")
    raise ValueError(_unknown_tag(tag))


def _unknown_tag(tag: str) -> str:
    shown = "!!" + tag[len(TAG):] if tag.startswith(TAG) else tag
    return (f"unknown tag {shown} (only !!str, !!int, !!float, !!bool, !!null, !!seq and "
            "!!map are read)")


# --- Reading the file ---------------------------------------------------------------------


def read_yaml_text(path: Any, filename: str | None = None) -> str:
    """The text of an input file, or :class:`YamlFileError` with one line.

    Refuses what is not a regular file (a FIFO, a device: before opening it for a read
    that would block), a file larger than :data:`MAX_BYTES` (before reading it) and one
    that is not UTF-8 (naming the line of the first bad byte).
    """
    filename = filename or str(path)
    try:
        raw = read_regular(path, MAX_BYTES)
    except NotARegularFile as exc:
        raise YamlFileError([f"{filename}:1: (top level): cannot read: it is "
                             f"{exc.strerror}"]) from None
    except FileTooLarge as exc:
        raise YamlFileError([f"{filename}:1: (top level): {exc.strerror}"]) from None
    except OSError as exc:
        raise YamlFileError([f"{filename}:1: (top level): cannot read: "
                             f"{exc.strerror or exc}"]) from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise YamlFileError([f"{filename}:{line}: (top level): not UTF-8 text "
                             f"(byte 0x{raw[exc.start]:02x} at offset {exc.start})"]) from None


# --- The event parsers --------------------------------------------------------------------


class _PyParser(_PyReader, _PyScanner, _PyParserBase):
    """PyYAML's pure-Python reader, scanner and parser: events only, nothing composed."""

    def __init__(self, text: str) -> None:
        _PyReader.__init__(self, text)
        _PyScanner.__init__(self)
        _PyParserBase.__init__(self)


def _c_parser(text: str) -> Any:
    return yaml.cyaml.CParser(text)


def _as_tuples(parser: Any) -> Iterator[tuple]:
    """A PyYAML parser's events as the builder reads them (those of
    :func:`taylor_npc.common.libyaml.events`): ``(kind, line, value, tag, anchor,
    plain)``; a syntax error is raised by the parser."""
    get = parser.get_event
    kinds = {yaml.MappingStartEvent: MAPPING_START, yaml.SequenceStartEvent: SEQUENCE_START,
             yaml.MappingEndEvent: MAPPING_END, yaml.SequenceEndEvent: SEQUENCE_END}
    while True:
        ev = get()
        t = type(ev)
        line = ev.start_mark.line + 1
        if t is yaml.ScalarEvent:
            yield (SCALAR, line, ev.value, ev.tag, ev.anchor, ev.implicit[0])
        elif t in kinds:
            yield (kinds[t], line, None, getattr(ev, "tag", None), getattr(ev, "anchor", None),
                   False)
        elif t is yaml.AliasEvent:
            yield (ALIAS, line, None, None, ev.anchor, False)
        elif t is yaml.DocumentStartEvent:
            yield (DOCUMENT_START, line, None, None, None, False)
        elif t is yaml.StreamEndEvent:
            yield (STREAM_END, line, None, None, None, False)
            return


def _yaml_error_line(exc: Exception, filename: str, text: str) -> str:
    if isinstance(exc, yaml.reader.ReaderError):  # a character YAML does not allow
        line = text.count("\n", 0, max(exc.position, 0)) + 1
        what = (f"#x{exc.character:04x}" if isinstance(exc.character, int)
                else repr(exc.character))
        return f"{filename}:{line}: not valid YAML: unacceptable character {what} ({exc.reason})"
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    line = mark.line + 1 if mark is not None else 1
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    return f"{filename}:{line}: not valid YAML: {problem}"


# --- Building the document from the events ------------------------------------------------

def _limit_message(what: str, max_nodes: int, max_depth: int) -> str:
    """The message of a broken limit (reported with the path of the top level)."""
    return {"values": f"more than {max_nodes} values, counting every use of an alias "
                      "(the limit)",
            "depth": f"nesting deeper than {max_depth} levels",
            "alias depth": f"nesting deeper than {max_depth} levels after expanding "
                           "aliases"}[what]


_SEQ, _MAP = 0, 1
_NO_KEY = object()  # a mapping waiting for its next key
_MERGE = object()  # the key ``<<``
_DROP = object()  # the value of a duplicate key: parsed (for errors), not kept


class _Frame:
    """A mapping or list being built, with the lines of what it holds so far."""

    __slots__ = ("kind", "obj", "lines", "slot", "start_line", "key", "key_line", "anchor",
                 "start_count", "inner", "merged")

    def __init__(self, kind: int, slot: Any, start_line: int, anchor: str | None,
                 start_count: int) -> None:
        self.kind = kind
        self.start_line = start_line
        self.obj: Any = {} if kind == _MAP else []
        self.lines: list[int] = []  # see Marks: value lines, or key and value lines
        self.slot = slot  # its key or index in its parent (for the paths of messages)
        self.key: Any = _NO_KEY  # for a mapping: the key whose value comes next
        self.key_line = 0
        self.anchor = anchor
        self.start_count = start_count
        self.inner = 0  # depth of the deepest collection inside, this one not counted
        self.merged: dict[Any, tuple[Any, int, int]] | None = None  # ``<<``: key -> value, lines


def _kind_name(v: Any) -> str:
    if isinstance(v, dict):
        return "a mapping"
    if isinstance(v, list):
        return "a list" if v else "an empty list"
    return "a scalar"


def _build(next_event: Callable[[], Any], filename: str, max_nodes: int,
           max_depth: int) -> tuple[Any, Marks, list[str]]:
    """The document of one event stream, with its marks (limits as given).

    Raises :class:`YamlFileError` on the first problem other than a duplicate key (those
    are returned, one line each), and ``yaml.YAMLError`` from the parser.
    """
    registry: dict[int, tuple[Any, list[int]]] = {}  # Marks' lines, container by container
    errors: list[str] = []
    anchors: dict[str, tuple[Any, int, int, int]] = {}  # value, size, depth, line
    open_anchors: dict[str, int] = {}  # anchors of collections not finished yet -> line
    stack: list[_Frame] = []
    cache: dict[str, Any] = {}  # plain scalar text -> value (a generated file repeats them)
    nonfinite: set[str] = set()  # texts read as NaN or infinity
    first_nonfinite: Path_ | None = None
    count = 0  # values so far, aliases expanded
    documents = 0
    root: Any = None
    root_line = 1

    def here() -> Path_:
        """Path of the node being read now (the mapping's, when that node is a key)."""
        path = tuple(f.slot for f in stack[1:])
        if stack:
            top = stack[-1]
            if top.kind == _SEQ:
                path += (len(top.obj),)
            elif top.key is _MERGE:
                path += ("<<",)
            elif top.key is not _NO_KEY and top.key is not _DROP:
                path += (top.key,)
        return path

    def fail(line: int, message: str, path: Path_ | None = None) -> None:
        where = here() if path is None else path
        raise YamlFileError([f"{filename}:{line}: {format_path(where)}: {message}"])

    def too_many(line: int) -> None:
        fail(line, _limit_message("values", max_nodes, max_depth), ())

    def register(name: str, value: Any, size: int, depth: int, line: int) -> None:
        if name in anchors or name in open_anchors:
            first = anchors[name][3] if name in anchors else open_anchors[name]
            fail(line, f"anchor &{name} is already defined on line {first}")
        anchors[name] = (value, size, depth, line)

    def merge(f: _Frame, value: Any, line: int) -> None:
        if isinstance(value, dict):
            sources = [value]
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            sources = value
        else:
            fail(line, "expected a mapping or list of mappings for merging, but found "
                       + _kind_name(value), tuple(g.slot for g in stack[1:]))
        if f.merged is None:
            f.merged = {}
        for src in sources:
            lines = registry[id(src)][1]
            for j, (k, v) in enumerate(src.items()):
                if k not in f.merged:  # an earlier source wins; the own keys win at close
                    f.merged[k] = (v, lines[2 * j], lines[2 * j + 1])

    def start_key(f: _Frame, value: Any, line: int, is_merge: bool) -> None:
        f.key_line = line
        if is_merge:
            f.key = _MERGE
        elif value in f.obj:
            j = 2 * list(f.obj).index(value)
            errors.append(f"{filename}:{line}: {format_path(here() + (value,))}: duplicate "
                          f"key (first given on line {f.lines[j]})")
            f.key = _DROP  # the value is still read (its errors count), then dropped
        else:
            f.key = value

    def put(top: _Frame, value: Any, line: int, merge_line: int) -> None:
        """Put a finished value into the collection being built; ``line`` is its line.
        (The scalars' hot path has this written out.)"""
        if top.kind == _SEQ:
            top.obj.append(value)
            top.lines.append(line)
            return
        key = top.key
        top.key = _NO_KEY
        if key is _MERGE:
            merge(top, value, merge_line)
        elif key is not _DROP:
            top.obj[key] = value
            top.lines.append(top.key_line)
            top.lines.append(line)

    def close(f: _Frame) -> Any:
        """The finished container of a frame, registered with its lines."""
        if not f.merged:
            registry[id(f.obj)] = (f.obj, f.lines)
            return f.obj
        # merged keys first, as PyYAML orders them; the mapping's own values win
        own = {k: (f.lines[2 * j], f.lines[2 * j + 1]) for j, k in enumerate(f.obj)}
        value: dict[Any, Any] = {}
        lines: list[int] = []
        for k, (v, kl, vl) in f.merged.items():
            if k in own:
                value[k] = f.obj[k]
                lines += own[k]
            else:
                value[k] = v
                lines += [kl, vl]
        for k, v in f.obj.items():
            if k not in value:
                value[k] = v
                lines += own[k]
        registry[id(value)] = (value, lines)
        return value

    top: _Frame | None = None  # stack[-1]; the hot paths below are written out for speed
    with gc_paused():
        while True:
            kind, line, text, tag, anchor, plain = next_event()
            if kind == SCALAR:
                count += 1
                if count > max_nodes:
                    too_many(line)
                if tag is None:
                    if plain:
                        value = cache.get(text, _NO_KEY)
                        if value is _NO_KEY:
                            try:
                                value = cache[text] = resolve_scalar(text)
                            except ValueError as exc:
                                fail(line, str(exc))
                            if type(value) is float and not math.isfinite(value):
                                nonfinite.add(text)
                    else:
                        value = text
                        text = None  # not a plain scalar: neither ``<<`` nor non-finite
                else:
                    try:
                        value = _tagged(tag, text)
                    except ValueError as exc:
                        fail(line, str(exc))
                    if type(value) is float and not math.isfinite(value):
                        nonfinite.add(text)
                    elif text == "<<":
                        text = None  # a tagged ``<<`` is a key like any other
                if anchor is not None:
                    register(anchor, value, 1, 0, line)
                if nonfinite and text in nonfinite and first_nonfinite is None \
                        and type(value) is float and not (top is not None and top.kind == _MAP
                                                          and top.key is _NO_KEY):
                    first_nonfinite = here()
                if top is None:
                    root, root_line = value, line
                elif top.kind == _SEQ:
                    top.obj.append(value)
                    top.lines.append(line)
                elif top.key is _NO_KEY:  # a key
                    if text == "<<" or value in top.obj or top.merged is not None:
                        start_key(top, value, line, text == "<<")
                    else:  # the common case of start_key, written out
                        top.key = value
                        top.key_line = line
                else:  # put(top, value, line, line), written out
                    key = top.key
                    top.key = _NO_KEY
                    if key is _MERGE:
                        merge(top, value, line)
                    elif key is not _DROP:
                        top.obj[key] = value
                        top.lines.append(top.key_line)
                        top.lines.append(line)
            elif kind == MAPPING_START or kind == SEQUENCE_START:
                shape = _MAP if kind == MAPPING_START else _SEQ  # the frame's kind
                if top is None:
                    slot = None
                    root_line = line
                elif top.kind == _SEQ:
                    slot = len(top.obj)
                elif top.key is _NO_KEY:
                    fail(line, "a key must be a name, not "
                               + ("a mapping" if shape == _MAP else "a list"))
                else:
                    slot = "<<" if top.key is _MERGE else top.key
                count += 1
                if count > max_nodes:
                    too_many(line)
                if len(stack) >= max_depth:
                    fail(line, _limit_message("depth", max_nodes, max_depth), ())
                if tag is not None and tag != "!" and tag != TAG + ("map" if shape == _MAP else "seq"):
                    fail(line, _unknown_tag(tag))
                if anchor is not None:
                    register(anchor, None, 0, 0, line)  # refuses a second &name
                    del anchors[anchor]
                    open_anchors[anchor] = line
                f = _Frame(shape, slot, line, anchor, count)
                stack.append(f)
                top = f
            elif kind == MAPPING_END or kind == SEQUENCE_END:
                f = stack.pop()
                value = close(f)
                depth = f.inner + 1
                if f.anchor is not None:
                    del open_anchors[f.anchor]
                    register(f.anchor, value, count - f.start_count + 1, depth, f.start_line)
                if not stack:
                    top = None
                    root = value
                    continue
                top = stack[-1]
                if top.inner < depth:
                    top.inner = depth
                put(top, value, f.start_line, line)
            elif kind == ALIAS:
                name = anchor
                if name not in anchors:
                    if name in open_anchors:
                        fail(line, f"alias *{name} is inside the node it names "
                                   "(a recursive structure)")
                    fail(line, f"undefined alias *{name}")
                value, size, depth, _ = anchors[name]
                count += size
                if count > max_nodes:
                    too_many(line)
                if len(stack) + depth > max_depth:
                    fail(line, _limit_message("alias depth", max_nodes, max_depth), ())
                if top is None:
                    root, root_line = value, line
                    continue
                if top.inner < depth:
                    top.inner = depth
                if top.kind == _MAP and top.key is _NO_KEY:
                    if isinstance(value, (dict, list)):
                        fail(line, "a key must be a name, not " + _kind_name(value))
                    start_key(top, value, line, False)
                else:
                    put(top, value, line, line)
            elif kind == DOCUMENT_START:
                documents += 1
                if documents > 1:
                    raise YamlFileError([f"{filename}:{line}: not valid "
                                         "YAML: expected a single document, found another"])
            elif kind == STREAM_END:
                break
            elif kind == ERROR:  # libyaml's syntax error: see _load
                raise yaml.YAMLError(f"line {line}: {text}")
    marks = Marks(root, root_line, registry)
    marks.first_nonfinite = first_nonfinite
    return root, marks, errors


def load_yaml_with_marks(text: str, filename: str) -> tuple[Any, Marks, list[str]]:
    """Parse YAML, recording the line of every key and value.

    Parameters
    ----------
    text : str
    filename : str
        Used in messages only.

    Returns
    -------
    data : object
        The document as plain Python objects (None for an empty document).
    marks : Marks
    errors : list of str
        Duplicate keys (which plain PyYAML silently overwrites), one line each.

    Raises
    ------
    YamlFileError
        If the text is not valid YAML, breaks a limit (size, nesting, values) or holds
        something a study or system file cannot (an unknown tag, a list as a key).
    """
    return _load(text, filename, HAVE_LIBYAML)


def _load(text: str, filename: str, use_c: bool, max_nodes: int | None = None,
          max_depth: int | None = None, precount: bool = True,
          helpers: bool = True) -> tuple[Any, Marks, list[str]]:
    """The loader: ``use_c`` reads libyaml's events (through the C helpers of
    :mod:`taylor_npc.common.libyaml` where they run and ``helpers``, else through
    PyYAML's CParser), else the pure-Python parser's; ``precount`` lets the C count
    refuse a large file over a limit first."""
    # the limits are looked up here, not bound at definition, so a test may lower them
    max_nodes = MAX_NODES if max_nodes is None else max_nodes
    max_depth = MAX_DEPTH if max_depth is None else max_depth
    if len(text) > MAX_BYTES:
        raise YamlFileError([f"{filename}:1: (top level): text is {len(text)} characters, "
                             f"the limit is {MAX_BYTES}"])
    if use_c and precount and len(text) >= libyaml.PRECOUNT_BYTES:
        # A large file: counted by libyaml in C first, so that one over a limit is
        # refused at C's speed, with the builder's message at the builder's line.
        broken = libyaml.first_broken_limit(text, max_nodes, max_depth)
        if broken is not None:
            what, line = broken
            raise YamlFileError([f"{filename}:{line}: (top level): "
                                 f"{_limit_message(what, max_nodes, max_depth)}"])
    parser = None
    events = libyaml.events(text) if use_c and helpers else None
    try:
        if events is None:
            parser = _c_parser(text) if use_c else _PyParser(text)
            events = _as_tuples(parser)
    except yaml.YAMLError as exc:  # the pure-Python reader checks every character first
        raise YamlFileError([_yaml_error_line(exc, filename, text)]) from None
    try:
        return _build(events.__next__, filename, max_nodes, max_depth)
    except yaml.YAMLError as exc:
        if use_c:  # the pure-Python parser's message and line, the same on every machine
            return _load(text, filename, False, max_nodes, max_depth)
        raise YamlFileError([_yaml_error_line(exc, filename, text)]) from None
    finally:
        events.close()  # the C reader's parser is freed now, not when collected
        if parser is not None:
            parser.dispose()


def parse_yaml_value(text: str) -> Any:
    """One value written in YAML, read like a value in a study or system file.

    Used for ``--set NAME=VALUE``: ``1e-12`` is a float, ``true`` a boolean, ``abc`` a
    string, ``[1, 2]`` a list.

    Raises
    ------
    ValueError
        With the problem (not valid YAML, an unknown tag), without a file name.
    """
    def problem(line: str) -> str:  # ":1: (top level): what" -> "what"
        return re.sub(r"^:\d+: (?:\(top level\): )?", "", line)

    try:
        data, _, errors = load_yaml_with_marks(text, "")
    except YamlFileError as exc:
        raise ValueError(problem(exc.errors[0])) from None
    if errors:
        raise ValueError(problem(errors[0]))
    return data


def format_path(path: Path_) -> str:
    """``("design", "product", 1, "grid")`` -> ``design.product[1].grid``."""
    out = ""
    for p in path:
        if isinstance(p, int) and not isinstance(p, bool):
            out += f"[{p}]"
        else:
            out += ("." if out else "") + str(p)
    return out or "(top level)"


def first_nonfinite(data: Any, path: Path_ = ()) -> Path_ | None:
    """Path of the first NaN or infinity in a parsed document, None when there is none.

    Walks with a stack, not recursion, and visits a value shared through an alias once.
    """
    todo = [(data, path)]
    seen: set[int] = set()
    while todo:
        node, p = todo.pop()
        if isinstance(node, float):
            if not math.isfinite(node):
                return p
            continue
        if isinstance(node, dict):
            items = list(node.items())
        elif isinstance(node, list):
            items = list(enumerate(node))
        else:
            continue
        if id(node) in seen:
            continue
        seen.add(id(node))
        todo.extend((v, p + (k,)) for k, v in reversed(items))
    return None

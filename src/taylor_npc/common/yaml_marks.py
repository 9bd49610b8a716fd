"""YAML with line marks: the loader under both system files and study files.

Every key and value keeps its line, so that a message can say ``FILE:LINE: key.path:
what is wrong``; duplicate keys, which plain PyYAML silently overwrites, are reported.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

import yaml

__all__ = ["YamlFileError", "Marks", "load_yaml_with_marks", "read_yaml_text", "format_path",
           "MAX_BYTES", "MAX_DEPTH", "MAX_NODES", "first_nonfinite"]

# Limits of an input file, checked before anything is built from it: a study or system
# file is written by hand or by a short script, so these are far above any real one and
# far below what takes more than a second or a few MB to read.
MAX_BYTES = 16 * 1024 * 1024  # size of the file
MAX_DEPTH = 100  # nesting of mappings and lists
MAX_NODES = 1_000_000  # values built, counting every use of an alias (billion laughs)


class YamlFileError(ValueError):
    """An input file that cannot be used; ``errors`` holds one line per problem."""

    def __init__(self, errors: list[str]) -> None:
        super().__init__("\n".join(errors))
        self.errors = errors



Path_ = tuple  # a key path: tuple of str keys and int indices


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads ``1e-8`` as a float (YAML 1.1 wants ``1.0e-8``)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+][0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)


@dataclass
class Marks:
    """Line numbers (1-based) of every key and value in a YAML document."""

    key_line: dict[Path_, int] = field(default_factory=dict)
    value_line: dict[Path_, int] = field(default_factory=dict)

    def line(self, path: Path_, of_key: bool = False) -> int:
        """Line of the value at ``path`` (or of its key), falling back to the parent."""
        path = tuple(path)
        while True:
            table = self.key_line if of_key else self.value_line
            if path in table:
                return table[path]
            if path in self.value_line:
                return self.value_line[path]
            if not path:
                return 1
            path = path[:-1]


def read_yaml_text(path: Any, filename: str | None = None) -> str:
    """The text of an input file, or :class:`YamlFileError` with one line.

    Refuses a file larger than :data:`MAX_BYTES` (before reading it) and one that is
    not UTF-8 (naming the line of the first bad byte).
    """
    import os

    filename = filename or str(path)
    try:
        size = os.stat(path).st_size
        if size > MAX_BYTES:
            raise YamlFileError([f"{filename}:1: (top level): file is {size} bytes, "
                                 f"the limit is {MAX_BYTES}"])
        with open(path, "rb") as f:
            raw = f.read(MAX_BYTES + 1)
    except OSError as exc:
        raise YamlFileError([f"{filename}:1: (top level): cannot read: "
                             f"{exc.strerror or exc}"]) from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise YamlFileError([f"{filename}:{line}: (top level): not UTF-8 text "
                             f"(byte 0x{raw[exc.start]:02x} at offset {exc.start})"]) from None


def _check_structure(text: str, filename: str) -> None:
    """Nesting depth and size from the token stream, which is read without recursion.

    PyYAML's composer recurses once per level of nesting, so 10,000 nested ``[`` end
    in a RecursionError; the scanner does not.
    """
    if len(text) > MAX_BYTES:
        raise YamlFileError([f"{filename}:1: (top level): text is {len(text)} characters, "
                             f"the limit is {MAX_BYTES}"])
    opening = (yaml.BlockMappingStartToken, yaml.BlockSequenceStartToken,
               yaml.FlowMappingStartToken, yaml.FlowSequenceStartToken)
    closing = (yaml.BlockEndToken, yaml.FlowMappingEndToken, yaml.FlowSequenceEndToken)
    depth = 0
    try:
        for tok in yaml.scan(text, Loader=_Loader):
            if isinstance(tok, opening):
                depth += 1
                if depth > MAX_DEPTH:
                    raise YamlFileError([f"{filename}:{tok.start_mark.line + 1}: (top level): "
                                         f"nesting deeper than {MAX_DEPTH} levels"])
            elif isinstance(tok, closing):
                depth -= 1
    except yaml.YAMLError as exc:
        raise YamlFileError([_yaml_error_line(exc, filename)]) from None


def _yaml_error_line(exc: Exception, filename: str) -> str:
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    line = mark.line + 1 if mark is not None else 1
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    return f"{filename}:{line}: not valid YAML: {problem}"


def _check_expansion(root: yaml.Node, filename: str) -> None:
    """Refuse a document whose aliases expand past :data:`MAX_NODES` values or
    :data:`MAX_DEPTH` levels (billion laughs), counting each node once (memoised)."""
    sizes: dict[int, tuple[int, int]] = {}  # id(node) -> (values, depth) once expanded

    def size(n: yaml.Node, level: int) -> tuple[int, int]:
        if id(n) in sizes:
            return sizes[id(n)]
        if level > MAX_DEPTH:
            raise YamlFileError([f"{filename}:{n.start_mark.line + 1}: (top level): nesting "
                                 f"deeper than {MAX_DEPTH} levels after expanding aliases"])
        count, depth = 1, 0
        if isinstance(n, yaml.MappingNode):
            children = [c for kv in n.value for c in kv]
        elif isinstance(n, yaml.SequenceNode):
            children = list(n.value)
        else:
            children = []
        for c in children:
            c_count, c_depth = size(c, level + 1)
            count, depth = count + c_count, max(depth, c_depth + 1)
            if count > MAX_NODES or level + depth > MAX_DEPTH:
                break
        sizes[id(n)] = (count, depth)
        if depth > MAX_DEPTH:
            raise YamlFileError([f"{filename}:{n.start_mark.line + 1}: (top level): nesting "
                                 f"deeper than {MAX_DEPTH} levels after expanding aliases"])
        if count > MAX_NODES:
            raise YamlFileError([f"{filename}:{n.start_mark.line + 1}: (top level): "
                                 f"more than {MAX_NODES} values after expanding aliases "
                                 f"(the limit)"])
        return count, depth

    size(root, 0)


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
        The document as plain Python objects.
    marks : Marks
    errors : list of str
        Duplicate keys (which plain PyYAML silently overwrites), one line each.

    Raises
    ------
    YamlFileError
        If the text is not valid YAML.
    """
    _check_structure(text, filename)
    loader = _Loader(text)
    marks = Marks()
    errors: list[str] = []

    try:
        try:
            node = loader.get_single_node()
        except yaml.YAMLError as exc:
            raise YamlFileError([_yaml_error_line(exc, filename)]) from None
        if node is None:
            return None, marks, errors
        _check_expansion(node, filename)

        def build(n: yaml.Node, path: Path_) -> Any:
            marks.value_line[path] = n.start_mark.line + 1
            if isinstance(n, yaml.MappingNode):
                try:
                    loader.flatten_mapping(n)
                except yaml.YAMLError as exc:
                    mark = getattr(exc, "problem_mark", None) or n.start_mark
                    raise YamlFileError([f"{filename}:{mark.line + 1}: {format_path(path)}: "
                                         f"{getattr(exc, 'problem', None) or exc}"]) from None
                out: dict[Any, Any] = {}
                for kn, vn in n.value:
                    if not isinstance(kn, yaml.ScalarNode):
                        kind = "a list" if isinstance(kn, yaml.SequenceNode) else "a mapping"
                        raise YamlFileError([f"{filename}:{kn.start_mark.line + 1}: "
                                             f"{format_path(path)}: a key must be a name, "
                                             f"not {kind}"])
                    key = construct(kn, path)
                    sub = path + (key,)
                    if key in out:
                        errors.append(
                            f"{filename}:{kn.start_mark.line + 1}: {format_path(sub)}: "
                            f"duplicate key (first given on line {marks.key_line[sub]})"
                        )
                        continue
                    marks.key_line[sub] = kn.start_mark.line + 1
                    out[key] = build(vn, sub)
                return out
            if isinstance(n, yaml.SequenceNode):
                return [build(item, path + (i,)) for i, item in enumerate(n.value)]
            return construct(n, path)

        def construct(n: yaml.Node, path: Path_) -> Any:
            try:
                return loader.construct_object(n, deep=True)
            except yaml.YAMLError as exc:  # an unknown tag (!foo), a bad !!binary ...
                problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
                raise YamlFileError([f"{filename}:{n.start_mark.line + 1}: "
                                     f"{format_path(path)}: {problem}"]) from None
            except (ValueError, OverflowError) as exc:  # e.g. a timestamp out of range
                raise YamlFileError([f"{filename}:{n.start_mark.line + 1}: "
                                     f"{format_path(path)}: {exc}"]) from None

        data = build(node, ())
    finally:
        loader.dispose()
    return data, marks, errors


def format_path(path: Path_) -> str:
    """``("design", "product", 1, "grid")`` -> ``design.product[1].grid``."""
    out = ""
    for p in path:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out += ("." if out else "") + str(p)
    return out or "(top level)"


def first_nonfinite(data: Any, path: Path_ = ()) -> Path_ | None:
    """Path of the first NaN or infinity in a parsed document, None when there is none."""
    import math

    if isinstance(data, float) and not math.isfinite(data):
        return path
    if isinstance(data, dict):
        items = data.items()
    elif isinstance(data, list):
        items = enumerate(data)
    else:
        return None
    for k, v in items:
        found = first_nonfinite(v, path + (k,))
        if found is not None:
            return found
    return None

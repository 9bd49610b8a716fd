"""YAML with line marks: the loader under both system files and study files.

Every key and value keeps its line, so that a message can say ``FILE:LINE: key.path:
what is wrong``; duplicate keys, which plain PyYAML silently overwrites, are reported.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

import yaml

__all__ = ["YamlFileError", "Marks", "load_yaml_with_marks", "format_path"]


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
    loader = _Loader(text)
    marks = Marks()
    errors: list[str] = []
    try:
        try:
            node = loader.get_single_node()
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            line = mark.line + 1 if mark is not None else 1
            problem = getattr(exc, "problem", None) or str(exc)
            raise YamlFileError([f"{filename}:{line}: not valid YAML: {problem}"]) from None
        if node is None:
            return None, marks, errors

        def build(n: yaml.Node, path: Path_) -> Any:
            marks.value_line[path] = n.start_mark.line + 1
            if isinstance(n, yaml.MappingNode):
                loader.flatten_mapping(n)
                out: dict[Any, Any] = {}
                for kn, vn in n.value:
                    key = loader.construct_object(kn, deep=True)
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
            return loader.construct_object(n, deep=True)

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

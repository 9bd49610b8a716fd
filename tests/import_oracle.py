"""An FMU's ``taylor_npc`` modules by another reader than the build's walker: grimp (the
import graph import-linter checks the layers with).

The build's one walker is :func:`taylor_npc.fmi.runtime.collect_sources`; its answers
(the bundle, ``build.package_modules``) are checked against this closure: the modules the
adapter scripts name, then, to a fixed point, every ``taylor_npc`` module a module of the
set imports (grimp reads function-level imports too) and every package on its way (whose
``__init__`` runs on import).
"""
from __future__ import annotations

import ast
import functools
from pathlib import Path
from typing import Sequence

import grimp


@functools.lru_cache(maxsize=1)
def graph() -> grimp.ImportGraph:
    return grimp.build_graph("taylor_npc")


def closure(scripts: Sequence[Path]) -> set[str]:
    """The ``taylor_npc`` modules importing the top-level ``scripts`` can ever load."""
    g = graph()
    todo: set[str] = set()
    for script in scripts:
        for node in ast.walk(ast.parse(Path(script).read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                todo |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                todo |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
    todo = {m for m in todo if m in g.modules}
    seen: set[str] = set()
    while todo:
        module = todo.pop()
        if module in seen:
            continue
        seen.add(module)
        parts = module.split(".")
        todo |= {".".join(parts[:i]) for i in range(1, len(parts))}
        todo |= {m for m in g.find_modules_directly_imported_by(module)
                 if m.split(".")[0] == "taylor_npc"}
    return seen


def closure_files(scripts: Sequence[Path]) -> set[str]:
    """:func:`closure` as files relative to the ``taylor_npc`` folder (``control/x.py``,
    ``__init__.py`` for a package), found by the import system."""
    import importlib.util

    root = Path(importlib.util.find_spec("taylor_npc").origin).parent
    return {Path(importlib.util.find_spec(m).origin).relative_to(root).as_posix()
            for m in closure(scripts)}

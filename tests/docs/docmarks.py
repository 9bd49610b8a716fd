"""The markup that makes README.md, docs/*.md and examples/README.md executable.

A fenced block is run when its language is ``sh`` or ``python``; ``yaml``, ``text`` and
unlabelled blocks are data. Markers are HTML comments on the line just before a fence,
invisible on GitHub and in mkdocs:

``<!-- skip: REASON -->``
    the next block is not run (REASON says why: it takes minutes, it needs a terminal).
``<!-- file: PATH -->``
    the next block (any language) is written to PATH in the page's working folder.
``<!-- env: NAME=VALUE ... -->``
    the next block runs with these environment variables; the page must say so.

A block whose info string is ``text output`` is what the run block before it prints:
each of its lines must be found, in order, among the printed lines; ``...`` matches any
text, and each number matches a printed number within half a unit of its last printed
digit. The blocks of one page run in order, in one working folder, so a later block sees
what an earlier one wrote.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

__all__ = ["Block", "parse", "lines_match", "find_missing"]

_FENCE = re.compile(r"^(`{3,})\s*([\w+-]*)\s*(.*)$")
_MARK = re.compile(r"^<!--\s*(skip|file|env):\s*(.*?)\s*-->\s*$")
_NUM = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


@dataclass
class Block:
    """One fenced block of a page."""

    lang: str
    info: str
    text: str
    line: int
    marks: dict[str, str] = field(default_factory=dict)
    output: str | None = None  # the ``text output`` block after it, if any

    @property
    def runs(self) -> bool:
        return self.lang in ("sh", "python") and "skip" not in self.marks


def parse(markdown: str) -> list[Block]:
    """The fenced blocks of ``markdown``, with their markers and expected outputs."""
    lines = markdown.splitlines()
    blocks: list[Block] = []
    marks: dict[str, str] = {}
    i = 0
    while i < len(lines):
        m = _FENCE.match(lines[i])
        mark = _MARK.match(lines[i].strip())
        if mark:
            marks[mark.group(1)] = mark.group(2)
        elif m:
            fence, lang, info = m.group(1), m.group(2), m.group(3)
            j = i + 1
            while j < len(lines) and not lines[j].startswith(fence):
                j += 1
            block = Block(lang, info, "\n".join(lines[i + 1:j]) + "\n", i + 1, marks)
            marks = {}
            if lang == "text" and info == "output" and blocks:
                blocks[-1].output = block.text
            else:
                blocks.append(block)
            i = j
        elif lines[i].strip():
            marks = {} if not lines[i].lstrip().startswith("<!--") else marks
        i += 1
    return blocks


def _tolerance(token: str) -> float:
    mantissa, _, exp = token.lower().partition("e")
    decimals = len(mantissa.split(".")[1]) if "." in mantissa else 0
    return 0.5 * 10.0 ** (-decimals) * 10.0 ** (int(exp) if exp else 0)


def lines_match(expected: str, actual: str) -> bool:
    """One expected line against one printed line (numbers within printed precision)."""
    exp_parts = re.split(r"(\.\.\.|" + _NUM.pattern + ")", expected.strip())
    pattern, numbers = "", []
    for k, part in enumerate(exp_parts):
        if k % 2 == 0:
            pattern += re.escape(re.sub(r"\s+", " ", part)).replace(r"\ ", r"\s+")
        elif part == "...":
            pattern += ".*?"
        else:
            pattern += fr"(?<![\d.])(?P<n{len(numbers)}>{_NUM.pattern})(?![\d])"
            numbers.append(part)
    m = re.search(pattern, " ".join(actual.split()))
    if not m:
        return False
    for k, token in enumerate(numbers):
        got = float(m.group(f"n{k}"))
        if not math.isclose(got, float(token), rel_tol=0, abs_tol=_tolerance(token) * (1 + 1e-9)):
            return False
    return True


def find_missing(expected: str, printed: str) -> list[str]:
    """The expected lines not found, in order, among the printed ones."""
    out = printed.splitlines()
    pos, missing = 0, []
    for line in expected.splitlines():
        if not line.strip():
            continue
        for k in range(pos, len(out)):
            if lines_match(line, out[k]):
                pos = k + 1
                break
        else:
            missing.append(line)
    return missing

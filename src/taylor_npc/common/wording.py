"""Counts in messages: "1 run", "2 runs", "1 study", "3 studies"."""

from __future__ import annotations

__all__ = ["plural"]

_IRREGULAR = {"study": "studies", "was": "were", "is": "are", "FMU folder": "FMU folders"}


def plural(n: int | float, noun: str) -> str:
    """``n`` and ``noun``, the noun in the plural unless ``n`` is 1.

    >>> plural(1, "run"), plural(0, "run"), plural(3, "study")
    ('1 run', '0 runs', '3 studies')
    """
    word = noun if n == 1 else _IRREGULAR.get(noun, noun + "s")
    return f"{n:g} {word}" if isinstance(n, float) else f"{n} {word}"

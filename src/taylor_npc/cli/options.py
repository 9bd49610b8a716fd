"""Options that several subcommands share, so the same thing has the same name everywhere.

``--stop S`` is the stop time (simulated seconds) wherever a command takes one; the old
spelling ``--t-final`` of ``peers`` is still accepted, hidden from the help, and prints a
deprecation note (CHANGELOG, 0.2.0). ``--out`` is what a command writes, ``--quiet``
silences its progress and summary lines.
"""

from __future__ import annotations

import argparse
import math
import sys

__all__ = ["add_stop_argument", "finite", "DEPRECATED_ALIASES"]

#: old option -> the option that replaces it (kept for one release)
DEPRECATED_ALIASES = {"--t-final": "--stop"}


class _Deprecated(argparse.Action):
    def __call__(self, parser, namespace, values, option_string=None):
        print(f"{parser.prog}: note: {option_string} is deprecated, use "
              f"{DEPRECATED_ALIASES[option_string]}", file=sys.stderr)
        setattr(namespace, self.dest, values)


def finite(text: str) -> float:
    """argparse type: a finite number (``inf`` and ``nan`` are refused, naming the option)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return v


def add_stop_argument(p: argparse.ArgumentParser, help: str) -> None:
    """``--stop S`` (a finite float, default None), with the hidden deprecated ``--t-final``."""
    p.add_argument("--stop", type=finite, default=None, metavar="S", help=help)
    p.add_argument("--t-final", dest="stop", type=finite, action=_Deprecated,
                   help=argparse.SUPPRESS)

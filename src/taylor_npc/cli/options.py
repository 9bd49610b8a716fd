"""Options that several subcommands share, so the same thing has the same name everywhere.

``--stop S`` is the stop time (simulated seconds) wherever a command takes one; the old
spelling ``--t-final`` of ``peers`` is still accepted, hidden from the help, and prints a
deprecation note (CHANGELOG, 0.2.0). ``--out`` is what a command writes, ``--quiet``
silences its progress and summary lines.
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["add_stop_argument", "DEPRECATED_ALIASES"]

#: old option -> the option that replaces it (kept for one release)
DEPRECATED_ALIASES = {"--t-final": "--stop"}


class _Deprecated(argparse.Action):
    def __call__(self, parser, namespace, values, option_string=None):
        print(f"{parser.prog}: note: {option_string} is deprecated, use "
              f"{DEPRECATED_ALIASES[option_string]}", file=sys.stderr)
        setattr(namespace, self.dest, values)


def add_stop_argument(p: argparse.ArgumentParser, help: str) -> None:
    """``--stop S`` (float, default None), with the hidden deprecated ``--t-final``."""
    p.add_argument("--stop", type=float, default=None, metavar="S", help=help)
    p.add_argument("--t-final", dest="stop", type=float, action=_Deprecated,
                   help=argparse.SUPPRESS)

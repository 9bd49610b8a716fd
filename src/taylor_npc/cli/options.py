"""Options that several subcommands share, so the same thing has the same name everywhere.

``--stop S`` is the stop time (simulated seconds) wherever a command takes one; the old
spellings ``--t-final`` (``peers``) and ``--stop-time`` (``cross-check``) are still
accepted, hidden from the help, and print a deprecation note (CHANGELOG). ``--out`` is
what a command writes, ``--quiet`` silences its progress and summary lines, ``--fmus``
picks the twins (``python`` or ``native``). No option may be abbreviated
(``allow_abbrev=False`` on every parser): an abbreviation that works today would change
meaning silently the day an option with the same prefix is added.
"""

from __future__ import annotations

import argparse
import math
import sys

__all__ = ["add_stop_argument", "add_limit_arguments", "add_alias", "finite", "positive_int",
           "DEPRECATED_ALIASES"]

#: old option -> the option that replaces it (kept for one release), on every command
#: that has the new one
DEPRECATED_ALIASES = {"--t-final": "--stop", "--stop-time": "--stop"}


class _Deprecated(argparse.Action):
    """A hidden old spelling: stores like the new option and says it is deprecated."""

    def __init__(self, option_strings, dest, new: str = "", **kwargs):
        self.new = new
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"{parser.prog}: note: {option_string} is deprecated, use {self.new}",
              file=sys.stderr)
        setattr(namespace, self.dest, values)


def add_alias(p: argparse.ArgumentParser, old: str, new: str, **kwargs) -> None:
    """Accept ``old`` as a hidden, deprecated spelling of the option ``new`` of ``p``.

    ``kwargs`` are those of the new option (``type``, ``nargs``); the value goes to the
    same destination.
    """
    target = next(a for a in p._actions if new in a.option_strings)
    p.add_argument(old, dest=target.dest, action=_Deprecated, new=new, help=argparse.SUPPRESS,
                   **kwargs)


def finite(text: str) -> float:
    """argparse type: a finite number (``inf`` and ``nan`` are refused, naming the option)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return v


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return v


def add_stop_argument(p: argparse.ArgumentParser, help: str, default: float | None = None) -> None:
    """``--stop S`` (a finite float), with the hidden deprecated spellings."""
    p.add_argument("--stop", type=finite, default=default, metavar="S", help=help)
    for old, new in DEPRECATED_ALIASES.items():
        if new == "--stop":
            add_alias(p, old, new, type=finite)


def add_limit_arguments(p: argparse.ArgumentParser, study: bool = False) -> None:
    """``--max-samples N`` and ``--max-substeps N``: the cost limits of one run
    (:mod:`taylor_npc.common.limits`); ``study``: a study's ``limits:`` key sets them too."""
    from ..common.limits import MAX_SAMPLES, MAX_SUBSTEPS

    def default(key: str, value: int) -> str:
        return f"default: limits.{key}, else {value}" if study else f"default {value}"

    p.add_argument("--max-samples", type=positive_int, metavar="N",
                   help="refuse runs of more samples, (stop - start) / step "
                        f"({default('samples', MAX_SAMPLES)})")
    p.add_argument("--max-substeps", type=positive_int, metavar="N",
                   help="refuse runs whose sampled controllers compute more samples times "
                        "observer sub-steps (these grow with theta Ts, or are set by "
                        f"observer_substeps; {default('substeps', MAX_SUBSTEPS)})")

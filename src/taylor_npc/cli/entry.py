"""What every ``taylor-npc`` entry point shares: parsing (an unknown option refused by
the subcommand's own parser, ``--out`` checked before any work) and running the chosen
subcommand with interruptions turned into exit 130. ``cli/__init__.py`` builds the whole
parser; ``cli/run.py`` builds a ``run``-only one; both call :func:`run_cli`."""

from __future__ import annotations

import argparse
import sys
from typing import Any

__all__ = ["OUT_DEEPEST", "parse", "run_cli"]


#: Bytes of the longest relative path a command writes under ``--out`` (a study's
#: ``runs/.tmp-<id>.mcap.XXXXXXXX``, a cross-check tree's
#: ``fmus/2.0/cs/<platform>/taylor-npc/<version>/<Model>/<Model>_ref.opt``): checked with
#: the folder, so that no command fails on its deepest file after doing the work.
OUT_DEEPEST = 160


def parse(parser: argparse.ArgumentParser, argv: list[str] | None) -> argparse.Namespace:
    """``parser.parse_args``, except that an unknown option is refused by the subcommand's
    parser: its own usage line, not the top-level one (exit 2)."""
    from ..common.paths import path_problem, short_path

    args, extra = parser.parse_known_args(argv)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    if extra:
        sub.choices[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
    out = getattr(args, "out", None) or getattr(args, "dest", None)
    deepest = 0 if getattr(args, "out_is_file", False) else OUT_DEEPEST
    problem = path_problem(out, deepest=deepest) if out else None
    if problem is not None:  # ENAMETOOLONG at the first write, after work was done
        print(f"taylor-npc {args.command}: error: --out {short_path(out)}: {problem}",
              file=sys.stderr)
        raise SystemExit(2)
    return args


def run_cli(build: Any, argv: list[str] | None) -> int:
    """Parse ``argv`` with the parser ``build()`` makes and run the subcommand.

    SIGTERM and SIGHUP are Ctrl-C from here on, before the subcommands' modules are
    imported (:mod:`taylor_npc.common.interrupts`): an interruption in any phase is
    exit 130 with the command's one message.
    """
    from ..common.interrupts import reached, restore_signals, stop_signals_interrupt
    from .guard import guarded, interrupted

    previous = stop_signals_interrupt()
    try:
        reached("import")
        parser = build()
        try:
            args = parse(parser, argv)
        except SystemExit as exc:  # --help (0) or a bad option (2, one line naming it)
            return int(exc.code or 0) if not isinstance(exc.code, str) else 2
        return guarded(args)
    except KeyboardInterrupt as exc:  # before the subcommand's handler took over
        words = [a for a in (sys.argv[1:] if argv is None else argv) if not a.startswith("-")]
        return interrupted(words[0] if words else "taylor-npc", exc)
    finally:
        restore_signals(previous)

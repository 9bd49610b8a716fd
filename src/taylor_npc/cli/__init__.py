"""taylor-npc: closed-form nonlinear predictive control (Taylor approximation), its
studies, FMU co-simulations and reports.

Start with 'taylor-npc presets' (the named scenarios), then
'taylor-npc run studies/arm-nominal-observer.yaml --out results/arm' (a study, archived
in MCAP) and 'taylor-npc report results/arm'. 'taylor-npc COMMAND --help' describes
each command; docs/cli.md has them all.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

__all__ = ["main", "build_parser", "parse", "run_cli"]


def _presets(args: argparse.Namespace) -> int:
    from ..control import presets

    for name, sc in presets.PRESETS.items():
        print(f"{name:36s} {sc.kind:9s} stop={sc.t_final:g} s  Ts={sc.Ts:g} s")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The whole command line as one ``argparse`` parser (the CLI reference is made from it)."""
    from .. import __version__
    from . import cosim as cosim_cli, cross_check, demo, fmus, peers, report, run as study_cli

    parser = argparse.ArgumentParser(
        prog="taylor-npc", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"taylor-npc {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    p = sub.add_parser("presets", help="list the named scenarios (the paper's cases)",
                       description="List the named scenarios of taylor_npc.control.presets "
                                   "with their plant, stop time and sample period; a study "
                                   "or presets.get(NAME) takes them by name.")
    p.set_defaults(func=_presets)
    demo.add_parser(sub)
    study_cli.add_run_parser(sub)
    report.add_parser(sub)
    fmus.add_parser(sub)
    cosim_cli.add_parser(sub)
    cosim_cli.add_ssp_parser(sub)
    peers.add_parser(sub)
    cross_check.add_parser(sub)
    for p in (parser, *sub.choices.values()):
        p.allow_abbrev = False  # see cli/options.py: no option is taken by a prefix
    return parser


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


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (argparse's usage errors give 2)."""
    return run_cli(build_parser, argv)


if __name__ == "__main__":
    sys.exit(main())

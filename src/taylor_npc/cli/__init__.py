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

from .entry import OUT_DEEPEST, parse, run_cli

__all__ = ["OUT_DEEPEST", "build_parser", "main", "parse", "run_cli"]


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


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (argparse's usage errors give 2)."""
    return run_cli(build_parser, argv)


if __name__ == "__main__":
    sys.exit(main())

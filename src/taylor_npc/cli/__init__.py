"""The `taylor-npc` command line; each subcommand is owned by its module."""

from __future__ import annotations

import argparse
import sys

from .guard import guarded

__all__ = ["main"]


def _presets(args: argparse.Namespace) -> int:
    from ..control import presets

    for name, sc in presets.PRESETS.items():
        print(f"{name:36s} {sc.kind:9s} t_final={sc.t_final:g} s  Ts={sc.Ts:g} s")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from . import cosim as cosim_cli, demo, run as study_cli
    from ..fmi import cross_check
    from ..report import peers as peers_report, document as report

    parser = argparse.ArgumentParser(prog="taylor-npc", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("presets", help="list the named scenarios")
    p.set_defaults(func=_presets)
    demo.add_parser(sub)
    cosim_cli.add_parser(sub)
    cosim_cli.add_ssp_parser(sub)
    study_cli.add_run_parser(sub)
    peers_report.add_parser(sub)
    report.add_parser(sub)
    cross_check.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (argparse's usage errors give 2)."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # --help (0) or a bad option (2, one line naming it)
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    return guarded(args)


if __name__ == "__main__":
    sys.exit(main())

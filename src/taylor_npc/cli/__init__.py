"""The `taylor-npc` command line; each subcommand is owned by its module."""

from __future__ import annotations

import argparse
import sys

from ..control.errors import TaylorNPCError

__all__ = ["main"]


def _presets(args: argparse.Namespace) -> int:
    from ..control import presets

    for name, sc in presets.PRESETS.items():
        print(f"{name:36s} {sc.kind:9s} t_final={sc.t_final:g} s  Ts={sc.Ts:g} s")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from . import cosim as cosim_cli, demo, fmus, run as study_cli
    from ..report import peers as peers_report, document as report

    parser = argparse.ArgumentParser(prog="taylor-npc", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("presets", help="list the named scenarios")
    p.set_defaults(func=_presets)
    demo.add_parser(sub)
    fmus.add_parser(sub)
    cosim_cli.add_parser(sub)
    cosim_cli.add_ssp_parser(sub)
    study_cli.add_run_parser(sub)
    peers_report.add_parser(sub)
    report.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (TaylorNPCError, FileNotFoundError, KeyError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"taylor-npc {args.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

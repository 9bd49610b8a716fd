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
    from . import cosim as cosim_cli, demo, run as study_cli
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
    return parser


def guarded(args: argparse.Namespace) -> int:
    """Run a subcommand's handler; an error that escapes it is one line, never a traceback.

    Invalid input is exit 2; a file that cannot be read or written (an OSError) exit 1
    with the path and the OS error; Ctrl-C 130. Anything else is a bug of ours, reported
    in one line (``TAYLOR_NPC_TRACEBACK=1`` shows the traceback).
    """
    import os

    cmd = getattr(args, "command", None) or "taylor-npc"
    try:
        return int(args.func(args) or 0)
    except (TaylorNPCError, FileNotFoundError, KeyError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"taylor-npc {cmd}: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\ntaylor-npc {cmd}: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"taylor-npc {cmd}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 1
    except Exception as exc:  # noqa: BLE001 - the last line of defence
        if os.environ.get("TAYLOR_NPC_TRACEBACK"):
            raise
        print(f"taylor-npc {cmd}: internal error: {type(exc).__name__}: {exc} "
              "(please report it; TAYLOR_NPC_TRACEBACK=1 shows where)", file=sys.stderr)
        return 1


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (argparse's usage errors give 2)."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # --help (0) or a bad option (2, one line naming it)
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    return guarded(args)


if __name__ == "__main__":
    sys.exit(main())

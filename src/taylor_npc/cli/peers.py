"""``taylor-npc peers --out DIR``: every controller on the paper's scenarios, one table."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

from .options import add_stop_argument

__all__ = ["add_parser", "cmd_peers"]


def cmd_peers(args: argparse.Namespace) -> int:
    """Handler of ``peers``; returns the exit status."""
    from ..report.peers import count_cases, run_all, write_table
    from .progress import Progress

    kinds = tuple(args.only) if args.only else ("arm", "unicycle")
    controllers = tuple(args.controllers) if args.controllers else None
    if args.fmu_dir:
        os.environ["TAYLOR_NPC_FMU_DIR"] = str(Path(args.fmu_dir).resolve())
    progress = Progress(count_cases(kinds, controllers), None if args.quiet else sys.stderr)
    rows = run_all(args.stop, kinds, controllers, via=args.via,
                   progress=lambda r: progress.step(f"{r['case']}, {r['controller']}: {r['status']}"))
    table = write_table(rows, args.out, args.via)
    if not args.quiet:
        print(table)
    return 0


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add ``peers`` to the CLI's subparsers; returns the new parser."""
    from ..peers.scenarios import ARM_PEERS, UNICYCLE_PEERS

    p = sub.add_parser(
        "peers", help="run every controller on the paper's scenarios and write a comparison table",
        description="Run law (11)/(23)/(30) and the peers (computed torque, Kanayama, NMPC "
                    "with CasADi) on the paper's arm and unicycle cases, one after the other "
                    "in this process, and write OUT/peers.md and OUT/peers.json (errors, "
                    "input peaks, time per step). The full set takes a few minutes.")
    p.add_argument("--out", required=True, metavar="DIR", help="writes DIR/peers.md, DIR/peers.json")
    add_stop_argument(p, "simulated time of every run, s (default: each preset's)")
    p.add_argument("--only", nargs="+", choices=("arm", "unicycle"), help="plants to run")
    p.add_argument("--controllers", nargs="+", choices=sorted(set(ARM_PEERS + UNICYCLE_PEERS)),
                   help="controllers to run (default: all)")
    p.add_argument("--via", choices=("core", "master"), default="core",
                   help="core simulator (default) or co-simulation of the FMUs")
    p.add_argument("--fmu-dir", metavar="DIR", help="where the FMUs are (for --via master; "
                                                     "default: $TAYLOR_NPC_FMU_DIR, build/fmus)")
    p.add_argument("--quiet", action="store_true", help="no progress lines, no table on stdout")
    p.set_defaults(func=cmd_peers)
    return p

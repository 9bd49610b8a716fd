"""``taylor-npc report DIR [--out OUT]``: figures and report.md from the archive alone."""

from __future__ import annotations

import argparse
import sys
from typing import Any

__all__ = ["add_parser", "cmd_report"]


def cmd_report(args: argparse.Namespace) -> int:
    """Handler of ``report``; returns the exit status."""
    from ..report.document import build_report, report_steps
    from ..common.wording import plural
    from .progress import Progress

    progress = Progress(report_steps(args.dir), None if args.quiet else sys.stderr)
    skipped: list[str] = []
    path = build_report(args.dir, args.out, progress=progress.step, skipped=skipped)
    pngs = sorted(p.name for p in path.parent.glob("*.png"))
    for line in skipped:  # even with --quiet: what is missing is never silent
        print(f"taylor-npc report: skipped: {line}", file=sys.stderr)
    if not args.quiet:
        print(f"report written to {path.resolve()} ({plural(len(pngs), 'figure')}"
              + (f", {plural(len(skipped), 'item')} skipped" if skipped else "") + ")")
    return 1 if skipped else 0


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add ``report`` to the CLI's subparsers; returns the new parser."""
    p = sub.add_parser("report", help="figures and report.md from archived studies in DIR",
                       description="Read the study index and run files in DIR (one study's "
                                   "output folder, or a folder of them) and write PNG "
                                   "figures, Foxglove layouts and report.md into --out "
                                   "(default: DIR). Reads the archive only; runs nothing. "
                                   "Exit 1 if an item of the archive could not be read "
                                   "(listed in report.md and on stderr).")
    p.add_argument("dir", metavar="DIR", help="study output folder, or a folder of them")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="folder to write the report into (default: DIR)")
    p.add_argument("--quiet", action="store_true", help="no progress lines, no summary line")
    p.set_defaults(func=cmd_report)
    return p

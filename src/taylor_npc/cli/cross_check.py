"""``taylor-npc cross-check --out DIR``: FMI Cross-Check packages of the FMUs, checked.

The packages and the checks are :mod:`taylor_npc.fmi.cross_check`; this module is the
command: its options, its progress lines and its summary.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from typing import Any

from .options import add_alias, add_stop_argument

__all__ = ["add_parser", "cmd_cross_check"]


def _check_stop(stop: float) -> None:
    """``--stop``: after the start, and a closed loop the limits allow (before any work)."""
    from ..common.limits import MAX_SAMPLES
    from ..fmi.cross_check import loop_samples

    if not stop > 0.0:
        raise ValueError(f"--stop {stop:g}: must be greater than the start time 0 s")
    n = loop_samples(stop)
    if n > MAX_SAMPLES:
        raise ValueError(f"--stop {stop:g}: the closed loops that feed the inputs would be "
                         f"{n:.6g} samples, the limit is {MAX_SAMPLES}")


def cmd_cross_check(args: argparse.Namespace) -> int:
    """Handler of ``cross-check``; returns the exit status."""
    from ..common.wording import plural
    from ..fmi import cross_check as xc
    from .progress import Progress

    try:
        _check_stop(args.stop)
    except ValueError as exc:
        print(f"taylor-npc cross-check: error: {exc}", file=sys.stderr)
        return 2
    stream = None if args.quiet else sys.stderr
    out = Path(args.out)
    with tempfile.TemporaryDirectory(prefix="npc_xc_") as tmp:
        if args.fmu_files:
            fmus = xc.collect_fmus(args.fmu_files)
        else:
            if stream is not None:
                print("building the light pythonfmu FMUs and the native FMUs to package "
                      "(a minute or two)", file=stream, flush=True)
            fmus = xc.build_default(Path(tmp))
        written = Progress(len(fmus), stream)
        packages = xc.generate(fmus, out, args.stop, progress=lambda fmu, pk: written.step(
            f"packaged {fmu.name}: {', '.join(p.platform for p in pk)}"))
    if args.no_check:
        if not args.quiet:
            print(f"{plural(len(packages), 'package')} written into {out} (not checked)")
        return 0
    simulated = Progress(len(xc.simulated_here(packages)), stream)
    report = xc.check(out, packages, progress=lambda p: simulated.step(
        f"simulated back by fmpy: {p.name} ({p.platform})"))
    if not args.quiet:
        for folder, value in sorted(report.deviation.items()):
            print(f"simulated back by fmpy: {Path(folder).relative_to(out)}: max deviation "
                  f"from the reference {value:.3g} (relative to max(1, |y_ref|))")
        print(f"fmpy validate_vendor_repo: {plural(report.fmu_count, 'FMU folder')}, "
              f"{plural(report.result_count, 'result')}, "
              f"{plural(len(report.problems), 'problem')}")
    for problem in report.problems:  # even with --quiet: a failed check is never silent
        print(f"taylor-npc cross-check: problem: {problem}", file=sys.stderr)
    return 1 if report.problems else 0


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add ``cross-check`` to the CLI's subparsers; returns the new parser."""
    from ..fmi.cross_check import STOP_TIME

    p = sub.add_parser(
        "cross-check", help="write FMI Cross-Check packages of the FMUs and check them",
        description="Write FMI Cross-Check packages (fmus/2.0/cs/<platform>/taylor-npc/...: "
                    "the FMU, its inputs, the reference result, ReadMe.md) of the FMUs "
                    "given, or of the light pythonfmu and native FMUs built for it, then "
                    "simulate each back with fmpy and validate the tree with fmpy's "
                    "validate_vendor_repo. Exit 1 if the check found problems.")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="vendor tree to write (fmus/2.0/cs/<platform>/taylor-npc/...)")
    p.add_argument("--fmu-files", type=Path, nargs="+", metavar="FMU_OR_DIR",
                   help="FMU files or folders of them (default: build the light pythonfmu "
                        "FMUs and the native FMUs)")
    add_alias(p, "--fmus", "--fmu-files", type=Path, nargs="+")
    add_stop_argument(p, f"StopTime of every run, s (default {STOP_TIME:g})", STOP_TIME)
    p.add_argument("--no-check", action="store_true",
                   help="only write the packages (no fmpy simulation and validation)")
    p.add_argument("--quiet", action="store_true",
                   help="no progress lines, no summary (problems are still printed)")
    p.set_defaults(func=cmd_cross_check)
    return p

"""``taylor-npc run STUDY.yaml --out DIR``: the study subcommand.

``add_run_parser(subparsers)`` adds the subcommand to the package's CLI; the module
also runs on its own: ``python -m taylor_npc.cli.run run STUDY.yaml --out DIR``.

Exit status: 0 every run ok; 1 the study finished with failed runs (each recorded with
its reason), or a write to the output folder or the FMU extraction cache failed during
the study (disk full, read-only: one line naming the path and the error; the runs not
written stay pending); 2 an invalid study file or option (nothing written), an
unusable output folder (not a folder, locked, a path too long, runs of another study
without ``--allow-other-studies``) or an unreachable Dask scheduler; 130 interrupted by
SIGINT, SIGTERM or SIGHUP in any phase (finished runs are kept, the runs in flight stay
pending, the same command resumes).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from ..common.limits import MAX_RUNS, RUN_TIMEOUT_S
from .options import add_limit_arguments, positive_int

__all__ = ["add_run_parser", "cmd_run", "main"]


def _seconds(text: str) -> float:
    """argparse type: a finite number of seconds >= 0."""
    import math

    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not math.isfinite(v) or v < 0:
        raise argparse.ArgumentTypeError(f"expected finite seconds >= 0, got {text!r}")
    return v


def _scheduler(text: str) -> str:
    """argparse type: a Dask scheduler address, checked without contacting it."""
    from ..studies.dask_executor import parse_scheduler_address

    try:
        parse_scheduler_address(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


EXIT_OK, EXIT_FAILED_RUNS, EXIT_USAGE = 0, 1, 2


def add_run_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``run`` to an ``argparse`` subparsers object; returns the new parser."""
    p = subparsers.add_parser(
        "run",
        help="run a YAML study (sweep) locally or on a Dask cluster, archived in MCAP",
        description="Run every unfinished run of a study and archive each in "
                    "DIR/runs/<id>.mcap; a restart resumes where it stopped.",
    )
    p.add_argument("study", metavar="STUDY.yaml", help="the study file")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--workers", type=positive_int, metavar="N",
                   help="local worker processes (default: the study's, else all CPUs)")
    p.add_argument("--scheduler", metavar="ADDRESS", type=_scheduler,
                   help="Dask distributed scheduler address, SCHEME://HOST:PORT, e.g. "
                        "tcp://host:8786")
    p.add_argument("--retry-failed", action="store_true",
                   help="run the runs recorded as failed again")
    p.add_argument("--run-timeout", type=_seconds, metavar="S",
                   help="wall-clock limit of one run in seconds, 0 for none (default: the "
                        f"study's executor.run_timeout, else {RUN_TIMEOUT_S:g})")
    p.add_argument("--max-runs", type=positive_int, metavar="N",
                   help=f"refuse a design of more runs (default: limits.runs, else {MAX_RUNS})")
    add_limit_arguments(p, study=True)
    p.add_argument("--allow-other-studies", action="store_true",
                   help="add this study's runs to a DIR that holds runs of another study "
                        "(refused otherwise)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_run)
    return p


def cmd_run(args: argparse.Namespace) -> int:
    """Handler of ``run``; returns the exit status."""
    from ..common.blas_threads import one_from_start

    one_from_start()  # before numpy loads: its workers then inherit one BLAS thread
    from ..studies.runner import (ExecutorError, StorageError, StudyDirError, run_study,
                                  summary_table)
    from ..common.interrupts import reached
    from ..studies.schema import StudyError, load_study

    reached("validation")
    try:
        study = load_study(args.study, max_runs=args.max_runs, max_samples=args.max_samples,
                           max_substeps=args.max_substeps)
    except StudyError as exc:
        for line in exc.errors:
            print(line, file=sys.stderr)
        return EXIT_USAGE
    for line in study.warnings:
        print(line, file=sys.stderr)
    try:
        outcome = run_study(study, args.out, workers=args.workers, scheduler=args.scheduler,
                            retry_failed=args.retry_failed,
                            stream=None if args.quiet else sys.stderr,
                            run_timeout=args.run_timeout,
                            allow_other_studies=args.allow_other_studies)
    except (StudyDirError, ExecutorError) as exc:
        print(f"taylor-npc run: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except StorageError as exc:
        print(f"taylor-npc run: cannot write {exc}; the runs not written stay pending, "
              "run the same command again once this is fixed", file=sys.stderr)
        return EXIT_FAILED_RUNS
    print(summary_table(study, outcome))
    from ..studies.optimize import summary_lines  # the best trial of an optimisation

    for line in summary_lines(outcome.out_dir) if "optimize" in study.design else []:
        print(line)
    return EXIT_FAILED_RUNS if outcome.n_failed else EXIT_OK


def _run_only_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="taylor-npc", allow_abbrev=False)
    sub = parser.add_subparsers(dest="command", required=True)
    add_run_parser(sub).allow_abbrev = False
    return parser


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry point with the ``run`` subcommand only."""
    from .entry import run_cli

    return run_cli(_run_only_parser, argv)


if __name__ == "__main__":
    sys.exit(main())

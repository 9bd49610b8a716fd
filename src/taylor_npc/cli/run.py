"""``taylor-npc run STUDY.yaml --out DIR``: the study subcommand.

``add_run_parser(subparsers)`` adds the subcommand to the package's CLI; the module
also runs on its own: ``python -m taylor_npc.cli.run run STUDY.yaml --out DIR``.

Exit status: 0 every run ok; 1 the study finished with failed runs (each recorded with
its reason); 2 an invalid study file (nothing written), an unusable output folder or
an unreachable Dask scheduler; 130 interrupted (finished runs are kept, a restart
resumes).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

__all__ = ["add_run_parser", "cmd_run", "main"]

EXIT_OK, EXIT_FAILED_RUNS, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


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
    p.add_argument("--workers", type=int, metavar="N",
                   help="local worker processes (default: the study's, else all CPUs)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="Dask distributed scheduler address, e.g. tcp://host:8786")
    p.add_argument("--retry-failed", action="store_true",
                   help="run the runs recorded as failed again")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_run)
    return p


def cmd_run(args: argparse.Namespace) -> int:
    """Handler of ``run``; returns the exit status."""
    from ..studies.runner import ExecutorError, StudyDirError, run_study, summary_table
    from ..studies.schema import StudyError, load_study

    if args.workers is not None and args.workers < 1:
        print(f"taylor-npc run: --workers must be >= 1, got {args.workers}", file=sys.stderr)
        return EXIT_USAGE
    try:
        study = load_study(args.study)
    except StudyError as exc:
        for line in exc.errors:
            print(line, file=sys.stderr)
        return EXIT_USAGE
    try:
        outcome = run_study(study, args.out, workers=args.workers, scheduler=args.scheduler,
                            retry_failed=args.retry_failed,
                            stream=None if args.quiet else sys.stderr)
    except (StudyDirError, ExecutorError) as exc:
        print(f"taylor-npc run: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("\ninterrupted: finished runs are kept; run the same command to resume",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    print(summary_table(study, outcome))
    return EXIT_FAILED_RUNS if outcome.n_failed else EXIT_OK


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry point with the ``run`` subcommand only."""
    parser = argparse.ArgumentParser(prog="taylor-npc")
    sub = parser.add_subparsers(dest="command", required=True)
    add_run_parser(sub)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())

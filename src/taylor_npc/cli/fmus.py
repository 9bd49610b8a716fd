"""`taylor-npc build-fmus [NAME ...] [--out DIR] [--light | --native]`: build the FMUs.

The command line of the FMU build (:mod:`taylor_npc.fmi.build`), both as
``taylor-npc build-fmus`` (from the installed package: a wheel carries the adapters as
package data) and as ``python build_fmu.py`` in a source checkout, which writes into the
repository's ``build/fmus`` and keeps a cache in ``build/fmu-cache``.

Standard output lists the FMUs, one path a line. Standard error says, per FMU, whether
it was up to date, copied from the cache or built, with the elapsed time and an ETA on
every build (``--quiet``: nothing but errors).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
from pathlib import Path
from typing import Optional, Sequence

__all__ = ["add_arguments", "add_parser", "main", "run"]


def add_arguments(parser: argparse.ArgumentParser, default_dest: Path,
                  default_cache: Optional[Path] = None) -> None:
    """The arguments of ``build_fmu.py`` and ``taylor-npc build-fmus`` (one definition)."""
    from ..fmi import build

    parser.add_argument("names", nargs="*", metavar="NAME",
                        help=f"FMUs to build (default: all of {', '.join(build.ADAPTERS)})")
    parser.add_argument("--out", dest="dest", type=Path, metavar="DIR",
                        help=f"output folder (default: {default_dest}, and "
                             f"{default_dest / 'native'} with --native; --dest DIR is the same)")
    # --dest: the FMU build's own name for it (build_fmu.py since 0.1.0), kept as an alias
    parser.add_argument("--dest", dest="dest", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--light", action="store_true",
                        help="without the bundled Python: runs only where the build "
                             "machine's Python is installed at the same path")
    parser.add_argument("--native", action="store_true",
                        help="build the native C twins (source-code FMUs with linux64 and, "
                             "where mingw-w64 is installed, win64 binaries) instead of the "
                             "pythonfmu FMUs")
    cache_default = (f"${build.CACHE_ENV}, else {default_cache}" if default_cache
                     else f"${build.CACHE_ENV}, else none")
    parser.add_argument("--cache", type=Path, metavar="DIR",
                        help="a folder of built FMUs by content key, shared by builds: an "
                             f"FMU found there is copied instead of built (default: {cache_default})")
    parser.add_argument("--force", action="store_true",
                        help="build every FMU, even one that is up to date or cached")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    parser.set_defaults(default_dest=default_dest, default_cache=default_cache)


class _Report:
    """The progress lines of one build: a line per FMU, with an ETA over the builds."""

    def __init__(self, to_build: int, stream) -> None:
        from .progress import Progress

        self.stream = stream
        self.progress = Progress(max(to_build, 1), stream)

    def __call__(self, fmu: str, how: str) -> None:
        if how == "built":
            self.progress.step(f"{fmu} built")
        elif self.stream is not None:
            self.stream.write(f"{fmu}: {how}\n")
            self.stream.flush()


def run(args: argparse.Namespace, prog: str = "build_fmu.py") -> int:
    """Build what ``args`` asks; one line and status 2 for an unknown name, 1 for a
    build that cannot be done (a missing tool, a Python without libpython, a full or
    unwritable folder)."""
    from ..fmi import build
    from ..fmi.native import NativeBuildError

    default = Path(args.default_dest)
    dest = args.dest if args.dest is not None else (default / "native" if args.native
                                                    else default)
    cache = args.cache or (Path(os.environ[build.CACHE_ENV]) if os.environ.get(build.CACHE_ENV)
                           else args.default_cache)
    stream = None if args.quiet else sys.stderr
    names = list(args.names)
    try:
        if not names and not args.native and importlib.util.find_spec("casadi") is None:
            # NmpcController runs on CasADi (the [peers] extra): "all" means all that can be built
            names = [n for n in build.ADAPTERS if n not in build.NEEDS_CASADI]
            print(f"{prog}: note: {', '.join(build.NEEDS_CASADI)} skipped: it needs casadi "
                  "(pip install 'taylor-npc[peers]')", file=sys.stderr)
        plan = build.status(names or None, dest, light=args.light, native=args.native,
                            cache=cache)
        to_build = sum(s == "to build" for s in plan.values()) if not args.force else len(plan)
        if stream is not None and to_build:
            kind = "native" if args.native else "light" if args.light else "self-contained"
            stream.write(f"building {to_build} {kind} FMU{'s' * (to_build != 1)} into {dest} "
                         f"({len(plan) - to_build} up to date or cached)\n")
        fmus = build.build_all(dest, names or None, light=args.light, native=args.native,
                               cache=cache, force=args.force,
                               progress=_Report(to_build, stream))
    except build.UnknownFmuError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except build.BuildStorageError as exc:
        print(f"{prog}: error: {exc.strerror}", file=sys.stderr)
        return 1
    except subprocess.CalledProcessError as exc:
        print(f"{prog}: error: {Path(str(exc.cmd[0])).name} failed with exit status "
              f"{exc.returncode} (its messages are above)", file=sys.stderr)
        return 1
    except (build.runtime.BundleError, NativeBuildError, ValueError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 1
    for fmu in fmus:
        print(fmu)
    return 0


def _run(args: argparse.Namespace) -> int:
    return run(args, prog="taylor-npc build-fmus")


def add_parser(sub) -> None:
    """Register ``build-fmus`` on the ``taylor-npc`` subcommand parsers ``sub``."""
    from ..fmi import build

    p = sub.add_parser("build-fmus", help="build the FMUs (default: all, into ./build/fmus)",
                       description="Build the FMUs (default: all nine, into ./build/fmus; "
                                   "the native twins into ./build/fmus/native). An FMU whose "
                                   "sources did not change since it was built there is kept "
                                   "(\"up to date\"); one found in the cache is copied.")
    add_arguments(p, build.DEFAULT_DEST)
    p.set_defaults(func=_run)


def main(argv: Optional[Sequence[str]] = None, default_dest: Optional[Path] = None,
         default_cache: Optional[Path] = None) -> int:
    """Command-line entry point of ``build_fmu.py``.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments (default ``sys.argv[1:]``).
    default_dest, default_cache : pathlib.Path, optional
        The output and cache folders without ``--out`` and ``--cache`` (``build_fmu.py``:
        the repository's ``build/fmus`` and ``build/fmu-cache``).
    """
    from ..fmi import build

    parser = argparse.ArgumentParser(prog="build_fmu.py",
                                     description="Build the taylor-npc FMUs (default: all, "
                                                 "into build/fmus/).")
    add_arguments(parser, default_dest or build.DEFAULT_DEST, default_cache)
    return run(parser.parse_args(argv))

"""`taylor-npc build-fmus [NAME ...] [--out DIR] [--light]`: build the product's FMUs.

The same build as ``build_fmu.py`` (:mod:`taylor_npc.fmi.build`), from the installed
package: a wheel carries the adapters as package data.
"""

from __future__ import annotations

import argparse

__all__ = ["add_parser"]


def _run(args: argparse.Namespace) -> int:
    from ..fmi import build

    return build.run(args, prog="taylor-npc build-fmus")


def add_parser(sub) -> None:
    """Register ``build-fmus`` on the ``taylor-npc`` subcommand parsers ``sub``."""
    from ..fmi import build

    p = sub.add_parser("build-fmus", help="build the FMUs (default: all, into ./build/fmus)",
                       description=__doc__.splitlines()[0])
    build.add_arguments(p, build.DEFAULT_DEST)
    p.set_defaults(func=_run)

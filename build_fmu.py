"""Build every taylor-npc FMU into build/fmus/ (``python build_fmu.py --help``).

A thin script over :mod:`taylor_npc.fmi.build` (the build) and :mod:`taylor_npc.cli.fmus`
(its command line): the same as ``taylor-npc build-fmus``, except that it writes into this
repository's ``build/fmus`` and keeps built FMUs by content key in ``build/fmu-cache``,
wherever it is run from.
"""
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "src"))

from taylor_npc.fmi.build import *  # noqa: E402,F401,F403  (the module's API, for scripts)
from taylor_npc.cli.fmus import main as _cli_main  # noqa: E402


def main(argv=None) -> int:
    """``build_fmu.py [NAME ...] [--out DIR] [--light | --native] [--quiet] ...``."""
    return _cli_main(argv, default_dest=HERE / "build" / "fmus",
                     default_cache=HERE / "build" / "fmu-cache")


if __name__ == "__main__":
    sys.exit(main())

"""Build every taylor-npc FMU into ``build/fmus/`` (``python build_fmu.py --help``).

A thin script over :mod:`taylor_npc.fmi.build`, which holds the build itself.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent / "src"))

from taylor_npc.fmi.build import *  # noqa: E402,F401,F403  (the module's API, for scripts)
from taylor_npc.fmi.build import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())

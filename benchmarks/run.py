"""Run every benchmark in this folder: ``make bench``."""

from __future__ import annotations

import platform
import runpy
import sys
from datetime import date
from pathlib import Path

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))

ORDER = ["law.py", "simulate.py", "fmu_step.py", "cosim.py", "study_throughput.py", "peers.py",
         "native.py"]


def main() -> None:
    print(f"taylor-npc benchmarks, {date.today()}, {platform.processor() or platform.machine()}, "
          f"python {platform.python_version()}")
    for name in ORDER:
        path = HERE / name
        if path.exists():
            print()
            runpy.run_path(str(path), run_name="__main__")


if __name__ == "__main__":
    main()

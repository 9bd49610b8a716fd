"""Run every benchmark in this folder: ``make bench``; exit 1 if any of them failed.

Each benchmark runs in its own interpreter (``python benchmarks/NAME.py``), so one that
ends with ``sys.exit`` or ``os._exit`` (or crashes in an FMU) cannot end the others
early; its output streams through as it comes. Every ``*.py`` here is a benchmark
except this runner, helpers whose name starts with ``_`` and FMU sources (capitalised
names such as ``FloorSlave.py``). ``python benchmarks/run.py law simulate`` runs some.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: the cheap ones first; any other benchmark in the folder runs after these, by name
ORDER = ["law.py", "simulate.py", "fmu_step.py", "fmu_oop.py", "yaml_load.py", "cosim.py",
         "study_throughput.py", "peers.py", "native.py", "tuning.py"]


def benchmarks() -> list[Path]:
    """Every benchmark file of this folder, in :data:`ORDER` then by name."""
    found = {p.name: p for p in HERE.glob("*.py")
             if p.name != "run.py" and not p.name.startswith("_") and not p.name[0].isupper()}
    return [found[n] for n in ORDER if n in found] + [found[n] for n in sorted(set(found) - set(ORDER))]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    todo = [p for p in benchmarks() if not argv or p.stem in argv]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"taylor-npc benchmarks, {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, "
          f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"python {platform.python_version()}, load average {load:.1f}", flush=True)
    results = []
    for path in todo:
        print(f"\n=== {path.name}", flush=True)
        t0 = time.perf_counter()
        rc = subprocess.run([sys.executable, str(path)], cwd=HERE.parent).returncode
        results.append((path.name, rc, time.perf_counter() - t0))
    print("\n=== summary")
    for name, rc, wall in results:
        print(f"{name:24s} {'ok' if rc == 0 else f'FAILED (exit {rc})':18s} {wall:7.1f} s")
    failed = [name for name, rc, _ in results if rc != 0]
    if failed:
        print(f"{len(failed)} of {len(results)} benchmarks failed: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

"""Cost of the core closed-loop simulator per sample (arm with observer, unicycle).

Run: ``.venv/bin/python benchmarks/simulate.py``
"""

from __future__ import annotations

import statistics
import time

from _timing import row
from taylor_npc import presets
from taylor_npc.control.simulate import simulate


def main() -> None:
    print("core closed-loop simulator (median of 5 runs)")
    for name, t_final in (("arm-nominal-tight", 3.0), ("arm-integral-tight", 3.0), ("unicycle", 3.0)):
        sc = presets.get(name).with_(t_final=t_final)
        walls = []
        for _ in range(5):
            t0 = time.perf_counter()
            r = simulate(sc)
            walls.append(time.perf_counter() - t0)
        wall = statistics.median(walls)
        n = len(r.t) - 1
        print(row(f"{name}: wall per sample", wall / n * 1e6, "us", None,
                  f"real-time factor {t_final / wall:.1f}x, {r.plant_steps / n:.2f} plant steps/sample"))


if __name__ == "__main__":
    main()

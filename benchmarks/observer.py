"""Cost of the observer's discretisations, per sample (issue 16, point 3).

Usage::

    python benchmarks/observer.py [--n 3000]

Replays the measurements and torques of one closed-loop run of ``arm-nominal-tight``
(theta = 50 1/s, Ts = 1 ms) through :meth:`GauthierObserver.advance_history` and times
each call with ``time.perf_counter_ns``, for the default (one RK4 step, the line through
the last two samples), the cubic through the last four, and RK4 sub-steps chosen by the
rule ``theta Ts / n <= 0.025`` (docs/derivation.md section 7) at theta = 50 and 200.
Prints medians and the ratio to the default measured in the same run. No assertion.
"""
from __future__ import annotations

import argparse
import math
import statistics
import time

from taylor_npc import presets
from taylor_npc.control.observer import GauthierObserver
from taylor_npc.control.simulate import simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=3000, help="samples replayed per variant")
    args = ap.parse_args()
    sc = presets.get("arm-nominal-tight").with_(t_final=args.n * 1e-3 + 0.01)
    r = simulate(sc)
    q, tau = r["q"].tolist(), r["tau"].tolist()
    variants = []
    for theta in (50.0, 200.0):
        n_fine = math.ceil(theta * sc.Ts / 0.025)
        variants += [(f"theta {theta:g}, default (linear y, {GauthierObserver(sc.model, theta).substeps(sc.Ts)} RK4 step)",
                      GauthierObserver(sc.model, theta)),
                     (f"theta {theta:g}, cubic y", GauthierObserver(sc.model, theta, interpolation="cubic")),
                     (f"theta {theta:g}, {n_fine} sub-steps", GauthierObserver(sc.model, theta, substeps=n_fine)),
                     (f"theta {theta:g}, cubic y + {n_fine} sub-steps",
                      GauthierObserver(sc.model, theta, substeps=n_fine, interpolation="cubic"))]
    medians = {}
    for name, obs in variants:
        x = [0.0, 0.0, 0.0, 0.0]
        times = []
        for k in range(3, args.n):
            hist = q[k - 3:k + 1]
            t0 = time.perf_counter_ns()
            x = obs.advance_history(x, hist, tau[k - 1], sc.Ts)
            times.append(time.perf_counter_ns() - t0)
        medians[name] = statistics.median(times[100:]) / 1e3
    base = {}
    for name, us in medians.items():
        theta = name.split(",")[0]
        base.setdefault(theta, us)
        print(f"{name:45s} median {us:8.1f} us/sample   x{us / base[theta]:.2f} of the default")


if __name__ == "__main__":
    main()

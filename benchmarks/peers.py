"""Per-step compute cost of law (11) against each peer, in one run on one machine.

The inputs are those of a real closed loop: law (11) runs the preset
``arm-nominal-tight`` for 1 s (1000 samples, observer on) and the state estimate and
reference of every sample are recorded. Each controller then computes its torque for
that same sequence of inputs, in order (NMPC warm-starts from its previous sample, as
in the loop; its first, cold sample is left out). Figures:

* law only: closed forms timed over the whole sequence, median of 15 passes, per
  sample; NMPC timed per sample (``time.perf_counter``), median over the samples;
* controller step: one step of the sampled controller in the closed loop (law plus
  observer (33)), median over the run (:func:`taylor_npc.report.peers.simulate_timed`).

Ratios are peer / law (11). Run: ``.venv/bin/python benchmarks/peers.py``
(NMPC rows need ``pip install taylor-npc[peers]``).
"""

from __future__ import annotations

import importlib.util
import statistics
import time

import numpy as np

from _timing import row
from taylor_npc import presets
from taylor_npc.peers.computed_torque import ComputedTorqueLaw
from taylor_npc.peers.scenarios import peer_of
from taylor_npc.peers.controllers import simulate_timed

SAMPLES = 1000
AIM = 300.0  # issue 7: law (11) at least 300x cheaper than the cheapest NMPC variant


def recorded_inputs(sc):
    """(x_hat, q_ref, q_dot_ref, q_ddot_ref) of every sample of a closed loop with law (11)."""
    res, _ = simulate_timed(sc.with_(t_final=(SAMPLES - 1) * sc.Ts))
    # .tolist(): Python floats, as the controller gets them in the loop (numpy scalars
    # would double the cost of the closed forms)
    return [(res["x_hat"][k].tolist(), res["q_ref"][k].tolist(), res["q_dot_ref"][k].tolist(),
             res["q_ddot_ref"][k].tolist()) for k in range(res.t.size)]


def closed_form_us(torque, inputs, repeat: int = 15) -> tuple[float, float]:
    """Median and minimum over ``repeat`` passes of the time per sample, us."""
    samples = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for x, qr, qdr, qddr in inputs:
            torque(x, qr, qdr, qddr, None)
        samples.append((time.perf_counter() - t0) / len(inputs) * 1e6)
    return statistics.median(samples), min(samples)


def nmpc_us(nmpc, inputs) -> tuple[float, float]:
    """Median and 95th percentile of the warm-started solve, us."""
    warm = None
    times = []
    for x, qr, qdr, qddr in inputs:
        t0 = time.perf_counter()
        _, warm, _ = nmpc.solve(x, qr, qdr, qddr, warm)
        times.append(time.perf_counter() - t0)
    t = np.array(times[1:]) * 1e6  # the first sample is the cold start
    return float(np.median(t)), float(np.percentile(t, 95))


def main() -> None:
    sc = presets.get("arm-nominal-tight")
    inputs = recorded_inputs(sc)
    law = sc.law()
    ct = ComputedTorqueLaw.matching(sc.model, sc.h, sc.Q1)
    ours, ours_min = closed_form_us(law.torque, inputs)
    print(f"per-step compute cost, arm ({len(inputs)} samples of the closed loop "
          f"arm-nominal-tight; ratio = peer / law (11), medians)")
    print(row("law (11), closed form", ours, "us", 1.0, f"min {ours_min:.2f} us"))
    t_ct, t_ct_min = closed_form_us(ct.torque, inputs)
    print(row("computed torque", t_ct, "us", t_ct / ours, f"min {t_ct_min:.2f} us"))
    nmpc_medians = {}
    if importlib.util.find_spec("casadi") is None:
        print("NMPC: not measured (pip install taylor-npc[peers])")
    else:
        from taylor_npc.peers.nmpc import ArmNmpc

        for solver in ("ipopt", "sqp", "rti"):
            nm = ArmNmpc(sc.model, sc.h, sc.Q1, sc.Q2, sc.R, solver=solver)
            med, p95 = nmpc_us(nm, inputs)
            nmpc_medians[solver] = med
            print(row(f"NMPC {solver} (N = {nm.N}, 1 move)", med, "us", med / ours,
                      f"p95 {p95:.0f} us"))
    print()
    print("controller step in the closed loop (law + observer (33)), median")
    steps = {}
    for name in ("npc", "computed_torque") + (("nmpc_ipopt", "nmpc_sqp", "nmpc_rti")
                                               if nmpc_medians else ()):
        _, times = simulate_timed(peer_of(sc.with_(t_final=(SAMPLES - 1) * sc.Ts), name))
        steps[name] = statistics.median(times[1:]) * 1e6
        print(row(f"step: {name}", steps[name], "us", steps[name] / steps.get("npc", steps[name])))
    print()
    uni = presets.get("unicycle")
    res, _ = simulate_timed(uni.with_(t_final=(SAMPLES - 1) * uni.Ts))
    u_in = [(res["Z"][k].tolist(), res["Z_ref"][k].tolist(), res["Z_ref_dot"][k].tolist())
            for k in range(res.t.size)]
    print("per-step compute cost, unicycle (law only)")
    t30 = None
    for name, lw in (("law (30)", uni.law()), ("Kanayama", peer_of(uni, "kanayama").law())):
        samples = []
        for _ in range(15):
            t0 = time.perf_counter()
            for Z, Zr, Zrd in u_in:
                lw.control(Z, Zr, Zrd)
            samples.append((time.perf_counter() - t0) / len(u_in) * 1e6)
        t = statistics.median(samples)
        t30 = t30 or t
        print(row(name, t, "us", t / t30))
    if nmpc_medians:
        cheapest = min(nmpc_medians, key=nmpc_medians.get)
        ratio = nmpc_medians[cheapest] / ours
        print()
        print(f"cheapest NMPC variant: {cheapest}, {nmpc_medians[cheapest]:.0f} us per step = "
              f"{ratio:.0f} x law (11) (medians; {nmpc_medians[cheapest] / ours_min:.0f} x its "
              f"best pass); aim >= {AIM:.0f} x: {'met' if ratio >= AIM else 'NOT met'}")


if __name__ == "__main__":
    main()

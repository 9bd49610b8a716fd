"""`taylor-npc demo`: the paper's scenarios on the core, figures and a summary table."""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np

from . import presets
from .simulate import SimResult, simulate

__all__ = ["add_parser", "run_demo", "summarise"]


def summarise(name: str, r: SimResult, wall: float) -> dict:
    """Headline figures of one run (errors after the first 0.5 s, where the transient is over)."""
    row: dict = {"preset": name, "status": "ok" if r.error is None else f"failed: {r.error}", "wall_s": round(wall, 3)}
    late = r.t >= 0.5
    if "q" in r.signals:
        e = r["q"] - r["q_ref"]
        row.update(
            max_e1_after_0p5s=np.abs(e[late, 0]).max(),
            max_e2_after_0p5s=np.abs(e[late, 1]).max(),
            final_e2=e[-1, 1],
            max_abs_tau1=np.abs(r["tau"][:, 0]).max(),
            max_abs_tau2=np.abs(r["tau"][:, 1]).max(),
        )
    else:
        row.update(final_e_r=r["e_r"][-1], max_abs_v=np.abs(r["U"][:, 0]).max(), max_abs_w=np.abs(r["U"][:, 1]).max())
    return row


def run_demo(out: Path) -> list[dict]:
    from . import plots

    out.mkdir(parents=True, exist_ok=True)
    runs: dict[str, SimResult] = {}
    rows = []
    for name in presets.PRESETS:
        t0 = time.perf_counter()
        runs[name] = simulate(presets.get(name))
        rows.append(summarise(name, runs[name], time.perf_counter() - t0))
        print(f"  {name:36s} {rows[-1]['status']}  ({rows[-1]['wall_s']} s)")
    u = runs["unicycle"]
    figs = {
        "fig1_unicycle_path.png": plots.fig1_unicycle_path(u.t, u.signals),
        "fig2_unicycle_error.png": plots.fig2_unicycle_error(u.t, u.signals),
        "fig3_unicycle_inputs.png": plots.fig3_unicycle_inputs(u.t, u.signals),
    }
    nominal = {"tight": runs["arm-nominal-tight"].signals, "printed weights": runs["arm-nominal-printed"].signals}
    t_arm = runs["arm-nominal-tight"].t
    figs["fig4_arm_positions.png"] = plots.fig4_arm_positions(t_arm, nominal)
    figs["fig5_arm_velocities.png"] = plots.fig5_arm_velocities(t_arm, nominal)
    figs["fig6_observer_error.png"] = plots.fig6_observer_error(t_arm, runs["arm-nominal-tight"].signals)
    figs["fig7_torques.png"] = plots.fig7_torques(t_arm, nominal)
    mis = {
        "(a) no integral": runs["arm-mismatch-tight"].signals,
        "(b) integral, exact alpha": runs["arm-integral-tight"].signals,
        "(b') integral, printed alpha": runs["arm-integral-tight-printed-alpha"].signals,
    }
    figs["fig8_mismatch.png"] = plots.fig8_mismatch(runs["arm-mismatch-tight"].t, mis)
    for fname, fig in figs.items():
        plots.save(fig, out / fname)
    keys = sorted({k for r in rows for k in r}, key=lambda k: (k != "preset", k != "status", k))
    with open(out / "summary.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    return rows


def _main(args: argparse.Namespace) -> int:
    out = Path(args.out)
    print(f"running {len(presets.PRESETS)} paper scenarios on the core simulator")
    run_demo(out)
    print(f"figures and summary.csv written to {out.resolve()}")
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser("demo", help="run the paper's scenarios and write figures to --out")
    p.add_argument("--out", default="results", help="output folder (default: results)")
    p.set_defaults(func=_main)

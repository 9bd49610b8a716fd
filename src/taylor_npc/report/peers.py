"""``taylor-npc peers``: every controller on the paper's scenarios, in one table.

Each case is a core preset (:mod:`taylor_npc.control.presets`) with its plant, reference,
observer and sample period; only the controller changes
(:func:`taylor_npc.peers.scenarios.peer_of`).  All runs use the core simulator in this
process, one after the other, so the compute times are comparable.

``--via master`` runs the same cases as co-simulations of the FMUs instead
(:func:`taylor_npc.cosim.master.run_system` on ``studies/systems/*.yaml``: ArmController,
ComputedTorqueController, NmpcController, UnicycleController, KanayamaController),
with each case's parameters set on the FMUs; CasADi's ``sqpmethod`` variant has no FMU.
The controller step is not timed separately there: ``loop`` is the wall time of the
whole co-simulation per step (master, reference, controller and plant FMUs).

Columns
-------
``RMS error``
    sqrt(1/T int ||q - q_ref||^2 dt) over the whole run (the unicycle: the distance
    ``e_r`` of the measured point from the reference), trapezoidal rule, as the
    study metric ``rms_error``.
``max error (t >= t_settle)``
    max of the same error after the initial transient (t_settle = 0.5 s), where the
    methods differ; over the whole run the maximum is the initial error for all.
``max |u|``
    largest torque (arm, N m) or largest of |v| (m/s) and |w| (rad/s) (unicycle).
``step [us]``
    wall time of one controller step (law, observer, solver), median and 95th
    percentile over the run (``time.perf_counter``).
``loop [us]``
    wall time of the whole run divided by its number of samples.
"""

from __future__ import annotations

import importlib.util
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..control import presets
from ..peers.controllers import simulate_timed
from ..peers.scenarios import ARM_PEERS, UNICYCLE_PEERS, peer_of

__all__ = ["ARM_CASES", "UNICYCLE_CASES", "simulate_timed", "run_case", "run_all",
           "markdown_table", "count_cases", "write_table"]

T_SETTLE = 0.5  # s

_MISMATCH_FMU = {"plant.delta_m2": 5.0, "plant.delta_l2": 0.3, "plant.delta_I2": 1.0 / 6.0,
                 "plant.f_v": 10.0, "plant.f_c": 10.0}
_R_PRINTED_FMU = {"controller.R_11": 1e-8, "controller.R_22": 1e-8}

#: (label, preset, scenario changes, FMU parameters for ``--via master``): the paper's
#: arm scenarios (Section 3.2). R entries apply to the controllers that have R.
ARM_CASES = [
    ("nominal", "arm-nominal-tight", {}, {}),
    ("nominal, printed R", "arm-nominal-printed", {}, _R_PRINTED_FMU),
    ("nominal, measured velocities", "arm-nominal-tight", {"observer": False},
     {"controller.observer": False}),
    ("nominal, tau_max = 1000 N m", "arm-nominal-tight", {"tau_max": (1000.0, 1000.0)},
     {"controller.tau_max1": 1000.0, "controller.tau_max2": 1000.0}),
    ("mismatch", "arm-mismatch-tight", {}, _MISMATCH_FMU),
    ("mismatch, integral action", "arm-integral-tight", {},
     {**_MISMATCH_FMU, "controller.integral": True}),
]
#: The unicycle (Section 3.1), as printed and with speed limits (erratum 7).
UNICYCLE_CASES = [
    ("paper", "unicycle", {}, {}),
    ("v_max = 30 m/s, w_max = 20 rad/s", "unicycle", {"u_max": (30.0, 20.0)},
     {"controller.v_max": 30.0, "controller.w_max": 20.0}),
]
NMPC = tuple(c for c in ARM_PEERS if c.startswith("nmpc_"))
#: Controller -> (system file in studies/systems, FMU parameters) for ``--via master``.
MASTER_SYSTEMS = {
    "arm": {"npc": ("arm.yaml", {}), "computed_torque": ("arm-computed-torque.yaml", {}),
            "nmpc_ipopt": ("arm-nmpc.yaml", {"controller.rti": False}),
            "nmpc_rti": ("arm-nmpc.yaml", {"controller.rti": True})},
    "unicycle": {"npc": ("unicycle.yaml", {}), "kanayama": ("unicycle-kanayama.yaml", {})},
}
SYSTEMS_DIR = Path(__file__).resolve().parents[3] / "studies" / "systems"


def _rms(t: np.ndarray, e: np.ndarray) -> float:
    trapezoid = getattr(np, "trapezoid", None) or np.trapz
    return float(math.sqrt(trapezoid(e**2, t) / (t[-1] - t[0])))


def run_case(label: str, preset: str, changes: dict, controller: str,
             t_final: float | None = None, fmu_parameters: dict | None = None,
             via: str = "core") -> dict[str, Any]:
    """One controller on one case: the row of the table, as a dict.

    ``via = "master"`` co-simulates the FMUs with ``fmu_parameters`` instead.
    """
    sc = presets.get(preset).with_(**changes)
    if t_final is not None:
        sc = sc.with_(t_final=t_final)
    row: dict[str, Any] = {"case": label, "preset": preset, "controller": controller, "via": via}
    if controller in NMPC and sc.Q0 is not None:
        return {**row, "status": "n/a (no integral action in NMPC)"}
    if controller in NMPC and importlib.util.find_spec("casadi") is None:
        return {**row, "status": "n/a (pip install taylor-npc[peers])"}
    if via == "master":
        if controller not in MASTER_SYSTEMS[sc.kind]:
            return {**row, "status": "n/a (no FMU)"}
        t, sig, error, wall, times = _run_master(sc, controller, fmu_parameters or {})
    else:
        t0 = time.perf_counter()
        res, times = simulate_timed(peer_of(sc, controller))
        wall = time.perf_counter() - t0
        t, sig, error = res.t, res.signals, res.error
        row["solver_failures"] = res.info.get("n_failed", 0)
    if sc.kind == "arm":
        e = np.linalg.norm(sig["q"] - sig["q_ref"], axis=1)
        u_max: Any = float(np.nanmax(np.abs(sig["tau"])))
    else:
        e = np.hypot(*(sig["Z"][:, :2] - sig["Z_ref"][:, :2]).T)
        u_max = [float(v) for v in np.nanmax(np.abs(sig["U"]), axis=0)]
    ok = np.isfinite(e)
    late = ok & (t >= T_SETTLE)
    ts = np.array(times) * 1e6
    row.update({
        "status": "ok" if error is None else f"stopped: {error}",
        "rms_error": _rms(t[ok], e[ok]),
        "max_error_settled": float(e[late].max()) if late.any() else math.nan,
        "max_u": u_max,
        "step_us_median": float(np.median(ts)) if ts.size else math.nan,
        "step_us_p95": float(np.percentile(ts, 95)) if ts.size else math.nan,
        "loop_us": wall / t.size * 1e6,
        "steps": int(t.size),
        "t_final": sc.t_final,
    })
    return row


def _run_master(sc, controller: str, fmu_parameters: dict):
    """Co-simulate the case; signals renamed to the core simulator's columns."""
    from ..cosim.master import run_system
    from ..cosim.system import load_system

    file, own = MASTER_SYSTEMS[sc.kind][controller]
    params = {**fmu_parameters, **own}
    if controller == "computed_torque":  # no R; the PID's Ki of (23) is the FMU's start value
        params = {k: v for k, v in params.items() if not k.startswith("controller.R_")}
    t0 = time.perf_counter()
    r = run_system(load_system(SYSTEMS_DIR / file, params), stop=sc.t_final)
    wall = time.perf_counter() - t0
    s = r.signals
    if sc.kind == "arm":
        sig = {"q": np.c_[s["plant.q1"], s["plant.q2"]],
               "q_ref": np.c_[s["reference.q_ref1"], s["reference.q_ref2"]],
               "tau": np.c_[s["controller.tau1"], s["controller.tau2"]]}
    else:
        sig = {"Z": np.c_[s["plant.x"], s["plant.y"], s["plant.theta"]],
               "Z_ref": np.c_[s["reference.x_ref"], s["reference.y_ref"], s["reference.theta_ref"]],
               "U": np.c_[s["controller.v"], s["controller.w"]]}
    return r.t, sig, r.error, wall, []


def _plan(kinds: tuple[str, ...], controllers: tuple[str, ...] | None):
    plan = ([(c, ARM_PEERS) for c in ARM_CASES] if "arm" in kinds else []) + \
        ([(c, UNICYCLE_PEERS) for c in UNICYCLE_CASES] if "unicycle" in kinds else [])
    return [(case, controller) for case, peers in plan for controller in peers
            if controllers is None or controller in controllers]


def count_cases(kinds: tuple[str, ...] = ("arm", "unicycle"),
                controllers: tuple[str, ...] | None = None) -> int:
    """How many runs :func:`run_all` makes for these plants and controllers."""
    return len(_plan(kinds, controllers))


def run_all(t_final: float | None = None, kinds: tuple[str, ...] = ("arm", "unicycle"),
            controllers: tuple[str, ...] | None = None, progress=None,
            via: str = "core") -> list[dict[str, Any]]:
    """Every controller on every case of ``kinds`` (``via``: ``core`` or ``master``)."""
    rows = []
    for (label, preset, changes, fmu_parameters), controller in _plan(kinds, controllers):
        rows.append(run_case(label, preset, changes, controller, t_final, fmu_parameters, via))
        if progress:
            progress(rows[-1])
    return rows


def _fmt(v: Any, spec: str = ".3g") -> str:
    if isinstance(v, list):
        return " / ".join(_fmt(x, spec) for x in v)
    if isinstance(v, float):
        return format(v, spec)
    return str(v)


def markdown_table(rows: list[dict[str, Any]]) -> str:
    """The rows as a markdown table (one table per plant)."""
    out = []
    for kind, unit, u in (("arm", "rad", "max abs(tau) [N m]"),
                          ("unicycle", "m", "max abs(v) [m/s] / abs(w) [rad/s]")):
        sel = [r for r in rows if (presets.get(r["preset"]).kind == kind)]
        if not sel:
            continue
        out.append(f"### {'Two-link arm' if kind == 'arm' else 'Unicycle'}\n")
        out.append(f"| case | controller | RMS error [{unit}] | max error t >= {T_SETTLE:g} s "
                   f"[{unit}] | {u} | step median [us] | step p95 [us] | loop [us] | status |")
        out.append("|---|---|---:|---:|---:|---:|---:|---:|---|")
        for r in sel:
            if "rms_error" not in r:
                out.append(f"| {r['case']} | {r['controller']} | | | | | | | {r['status']} |")
                continue
            status = r["status"] + (f", {r['solver_failures']} solver failures"
                                    if r.get("solver_failures") else "")
            step = ("| | " if math.isnan(r["step_us_median"]) else
                    f"| {_fmt(r['step_us_median'], '.1f')} | {_fmt(r['step_us_p95'], '.1f')} ")
            out.append(f"| {r['case']} | {r['controller']} | {_fmt(r['rms_error'])} | "
                       f"{_fmt(r['max_error_settled'])} | {_fmt(r['max_u'], '.4g')} {step}| "
                       f"{_fmt(r['loop_us'], '.1f')} | {status} |")
        out.append("")
    return "\n".join(out)


def write_table(rows: list[dict[str, Any]], out: str | Path, via: str = "core") -> str:
    """Write ``out/peers.md`` and ``out/peers.json``; returns the markdown table."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table = markdown_table(rows)
    (out / "peers.md").write_text(
        f"# Peers on the paper's scenarios\n\nGenerated by `taylor-npc peers --via {via}`; "
        "columns: see `taylor_npc.report.peers`.\n\n" + table, encoding="utf-8")
    (out / "peers.json").write_text(json.dumps(rows, indent=1), encoding="utf-8")
    return table

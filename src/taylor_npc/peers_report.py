"""``taylor-npc peers``: every controller on the paper's scenarios, in one table.

Each case is a core preset (:mod:`taylor_npc.presets`) with its plant, reference,
observer and sample period; only the controller changes
(:func:`taylor_npc.peer_scenarios.peer_of`).  All runs use the core simulator in this
process, one after the other, so the compute times are comparable.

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
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from . import presets
from .peer_controllers import TimedController
from .peer_scenarios import ARM_PEERS, UNICYCLE_PEERS, peer_of
from .simulate import SimResult, simulate

__all__ = ["ARM_CASES", "UNICYCLE_CASES", "simulate_timed", "run_case", "run_all",
           "markdown_table", "add_parser"]

T_SETTLE = 0.5  # s

#: (label, preset, scenario changes): the paper's arm scenarios (Section 3.2).
ARM_CASES = [
    ("nominal", "arm-nominal-tight", {}),
    ("nominal, printed R", "arm-nominal-printed", {}),
    ("nominal, measured velocities", "arm-nominal-tight", {"observer": False}),
    ("nominal, tau_max = 1000 N m", "arm-nominal-tight", {"tau_max": (1000.0, 1000.0)}),
    ("mismatch", "arm-mismatch-tight", {}),
    ("mismatch, integral action", "arm-integral-tight", {}),
]
#: The unicycle (Section 3.1), as printed and with speed limits (erratum 7).
UNICYCLE_CASES = [
    ("paper", "unicycle", {}),
    ("v_max = 30 m/s, w_max = 20 rad/s", "unicycle", {"u_max": (30.0, 20.0)}),
]
NMPC = tuple(c for c in ARM_PEERS if c.startswith("nmpc-"))


def simulate_timed(sc) -> tuple[SimResult, list[float]]:
    """:func:`taylor_npc.simulate.simulate` with the wall time of every controller step."""
    base = type(sc)
    made: list[TimedController] = []

    class Timed(base):  # type: ignore[misc, valid-type]
        def controller(self):
            made.append(TimedController(base.controller(self)))
            return made[-1]

    res = simulate(Timed(**{f.name: getattr(sc, f.name) for f in fields(sc)}))
    res.info["n_failed"] = int(getattr(made[0], "n_failed", 0)) if made else 0
    return res, (made[0].times if made else [])


def _rms(t: np.ndarray, e: np.ndarray) -> float:
    trapezoid = getattr(np, "trapezoid", None) or np.trapz
    return float(math.sqrt(trapezoid(e**2, t) / (t[-1] - t[0])))


def run_case(label: str, preset: str, changes: dict, controller: str,
             t_final: float | None = None) -> dict[str, Any]:
    """One controller on one case: the row of the table, as a dict."""
    sc = presets.get(preset).with_(**changes)
    if t_final is not None:
        sc = sc.with_(t_final=t_final)
    row: dict[str, Any] = {"case": label, "preset": preset, "controller": controller}
    if controller in NMPC and sc.Q0 is not None:
        return {**row, "status": "n/a (no integral action in NMPC)"}
    if controller in NMPC and importlib.util.find_spec("casadi") is None:
        return {**row, "status": "n/a (pip install taylor-npc[peers])"}
    res, times = simulate_timed(peer_of(sc, controller))
    t = res.t
    if sc.kind == "arm":
        e = np.linalg.norm(res["q"] - res["q_ref"], axis=1)
        u_max = float(np.nanmax(np.abs(res["tau"])))
    else:
        e = res["e_r"]
        u_max = [float(v) for v in np.nanmax(np.abs(res["U"]), axis=0)]
    ok = np.isfinite(e)
    late = ok & (t >= T_SETTLE)
    ts = np.array(times) * 1e6
    row.update({
        "status": "ok" if res.error is None else f"stopped: {res.error}",
        "rms_error": _rms(t[ok], e[ok]),
        "max_error_settled": float(e[late].max()) if late.any() else math.nan,
        "max_u": u_max,
        "step_us_median": float(np.median(ts)),
        "step_us_p95": float(np.percentile(ts, 95)),
        "steps": len(times),
        "solver_failures": res.info.get("n_failed", 0),
        "t_final": sc.t_final,
    })
    return row


def run_all(t_final: float | None = None, kinds: tuple[str, ...] = ("arm", "unicycle"),
            controllers: tuple[str, ...] | None = None, progress=None) -> list[dict[str, Any]]:
    """Every controller on every case of ``kinds``."""
    rows = []
    plan = ([(c, ARM_PEERS) for c in ARM_CASES] if "arm" in kinds else []) + \
        ([(c, UNICYCLE_PEERS) for c in UNICYCLE_CASES] if "unicycle" in kinds else [])
    for (label, preset, changes), peers in plan:
        for controller in peers:
            if controllers is not None and controller not in controllers:
                continue
            rows.append(run_case(label, preset, changes, controller, t_final))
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
                   f"[{unit}] | {u} | step median [us] | step p95 [us] | status |")
        out.append("|---|---|---:|---:|---:|---:|---:|---|")
        for r in sel:
            if "rms_error" not in r:
                out.append(f"| {r['case']} | {r['controller']} | | | | | | {r['status']} |")
                continue
            status = r["status"] + (f", {r['solver_failures']} solver failures"
                                    if r.get("solver_failures") else "")
            out.append(f"| {r['case']} | {r['controller']} | {_fmt(r['rms_error'])} | "
                       f"{_fmt(r['max_error_settled'])} | {_fmt(r['max_u'], '.4g')} | "
                       f"{_fmt(r['step_us_median'], '.1f')} | {_fmt(r['step_us_p95'], '.1f')} | "
                       f"{status} |")
        out.append("")
    return "\n".join(out)


def cmd_peers(args: argparse.Namespace) -> int:
    kinds = tuple(args.only) if args.only else ("arm", "unicycle")
    controllers = tuple(args.controllers) if args.controllers else None
    rows = run_all(args.t_final, kinds, controllers,
                   progress=None if args.quiet else
                   lambda r: print(f"  {r['case']:32s} {r['controller']:16s} {r['status']}", flush=True))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table = markdown_table(rows)
    (out / "peers.md").write_text(
        "# Peers on the paper's scenarios\n\nGenerated by `taylor-npc peers`; columns: "
        "see `taylor_npc.peers_report`.\n\n" + table, encoding="utf-8")
    (out / "peers.json").write_text(json.dumps(rows, indent=1), encoding="utf-8")
    print(table)
    return 0


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``taylor-npc peers``."""
    p = subparsers.add_parser("peers", help="run every controller on the paper's scenarios "
                                            "and write a comparison table")
    p.add_argument("--out", required=True, metavar="DIR", help="writes DIR/peers.md, peers.json")
    p.add_argument("--t-final", type=float, default=None, metavar="S",
                   help="simulated time of every run (default: each preset's)")
    p.add_argument("--only", nargs="+", choices=("arm", "unicycle"), help="plants to run")
    p.add_argument("--controllers", nargs="+", choices=sorted(set(ARM_PEERS + UNICYCLE_PEERS)),
                   help="controllers to run (default: all)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_peers)
    return p

"""Backend ``core``: a study's runs on the core's own closed-loop simulator.

Study file::

    system: {backend: core, preset: arm-mismatch-tight}

starts every run from the named preset (:mod:`taylor_npc.control.presets`) and applies the
run's parameters. Parameter and signal names are those of the co-simulated system
files (``studies/systems/*.yaml``, backend ``cosim``): ``component.variable`` with
the FMUs' variable names, so one study runs on either backend by changing only its
``system`` entry, and the two can be compared run by run.

Arm (Section 3.2)
    ``controller.``: ``h``, ``Q1_11 Q1_22 Q2_11 Q2_22 R_11 R_22 Q0_11 Q0_22`` (the
    diagonals of the weights), ``integral`` (0/1: law (23) with Q0), ``printed_alpha``
    (0/1, erratum 1), ``ping`` (0/1: Ping's one-step law), ``observer`` (0/1),
    ``theta`` (1/s), ``observer_substeps`` (0: automatic), ``observer_cubic`` (0/1),
    ``tau_max1 tau_max2`` (N m, 0: no limit), ``Ts``, the model's
    ``m1 m2 l1 l2 lc1 lc2 I1 I2 g`` and the observer's start ``q_hat0_1 q_hat0_2
    q_dot_hat0_1 q_dot_hat0_2``. ``plant.``: ``m1 ... g``, the mismatch ``delta_m2
    delta_l2 delta_I2 f_v f_c coulomb_width``, the start ``q1_0 q2_0 q_dot1_0
    q_dot2_0``, ``rtol atol``. ``reference.``: ``amplitude a xi w1 w2
    printed_reading`` (0/1, erratum 2). ``experiment.stop`` (s). Groups: ``payload``
    (plant.delta_m2, plant.delta_l2, plant.delta_I2), ``friction`` (plant.f_v,
    plant.f_c) and ``mismatch`` (all five), each with levels ``nominal`` and ``paper``.
Unicycle (Section 3.1)
    ``controller.``: ``h``, ``Q_11 Q_22 Q_33 R_11 R_22``, ``d`` (the model's),
    ``v_max w_max`` (0: no limit), ``wrap_angle`` (0/1), ``Ts``. ``plant.``: ``d``,
    ``x_0 y_0 theta_0``, ``rtol atol``. ``reference.``: ``v_ref w_ref x_ref0 y_ref0
    theta_ref0 offset_reading d`` (offset_reading 0/1, erratum 7). ``experiment.stop``.

The core's Ts is one period for the controller and the plant's integration steps;
the simulation is deterministic and the seed is not used.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .system_api import Group
from ..common.records import RunFailure, RunResult, jsonable

__all__ = ["CoreSystem"]

_PHYS = ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2", "g")
_PLANT_ONLY = ("delta_m2", "delta_l2", "delta_I2", "f_v", "f_c", "coulomb_width")
_REF = ("amplitude", "a", "xi", "w1", "w2")

# Core simulator columns -> signal names, in the order of the column's components.
_ARM_COLUMNS = {
    "q": ["plant.q1", "plant.q2"],
    "q_dot": ["plant.q_dot1", "plant.q_dot2"],
    "q_ref": ["reference.q_ref1", "reference.q_ref2"],
    "q_dot_ref": ["reference.q_dot_ref1", "reference.q_dot_ref2"],
    "q_ddot_ref": ["reference.q_ddot_ref1", "reference.q_ddot_ref2"],
    "tau": ["controller.tau1", "controller.tau2"],
    "x_hat": ["controller.q_hat1", "controller.q_hat2", "controller.q_dot_hat1",
              "controller.q_dot_hat2"],
    "e0": ["controller.e0_1", "controller.e0_2"],
}
_UNI_COLUMNS = {
    "Z": ["plant.x", "plant.y", "plant.theta"],
    "Z_ref": ["reference.x_ref", "reference.y_ref", "reference.theta_ref"],
    "Z_ref_dot": ["reference.x_dot_ref", "reference.y_dot_ref", "reference.theta_dot_ref"],
    "U": ["controller.v", "controller.w"],
}
_UNI_ERRORS = ["controller.e_x", "controller.e_y", "controller.e_theta"]  # Z - Z_ref


def _limit(values: tuple[float, ...]) -> tuple[float | None, ...] | None:
    """FMU convention: 0 means no limit."""
    return None if all(v == 0.0 for v in values) else tuple(v or None for v in values)


def _unlimit(lim: Any, n: int) -> tuple[float, ...]:
    if lim is None:
        return (0.0,) * n
    return tuple(0.0 if v is None or v == float("inf") else float(v) for v in lim)


class CoreSystem:
    """A preset of the core simulator as a study :class:`~taylor_npc.studies.backends.System`.

    Parameters
    ----------
    preset : str
        Name in :data:`taylor_npc.control.presets.PRESETS`.
    """

    def __init__(self, preset: str) -> None:
        from ..control import presets

        self.preset = preset
        self.scenario = presets.get(preset)
        self.kind = self.scenario.kind

    # --- the System protocol ------------------------------------------------------------

    def identity(self) -> dict[str, Any]:
        """Backend, preset and every field of the preset scenario."""
        return {"backend": "core", "preset": self.preset,
                "scenario": jsonable(self.scenario.to_dict())}

    def parameters(self) -> dict[str, float]:
        """Every parameter with the preset's value."""
        sc = self.scenario
        if self.kind == "arm":
            c = {"h": sc.h, "integral": float(sc.Q0 is not None),
                 "printed_alpha": float(sc.coefficients == "printed"),
                 "ping": float(sc.method == "ping"), "observer": float(sc.observer),
                 "theta": sc.theta, "Ts": sc.Ts, "observer_substeps": sc.observer_substeps,
                 "observer_cubic": float(sc.observer_interpolation == "cubic")}
            for w in ("Q1", "Q2", "R"):
                c[f"{w}_11"], c[f"{w}_22"] = getattr(sc, w)
            c["Q0_11"], c["Q0_22"] = sc.Q0 if sc.Q0 is not None else (1e4, 1e4)
            c["tau_max1"], c["tau_max2"] = _unlimit(sc.tau_max, 2)
            c.update({k: getattr(sc.model, k) for k in _PHYS})
            c.update(zip(("q_hat0_1", "q_hat0_2", "q_dot_hat0_1", "q_dot_hat0_2"), sc.x_hat0))
            pl = {k: getattr(sc.plant, k) for k in _PHYS + _PLANT_ONLY}
            pl.update(zip(("q1_0", "q2_0", "q_dot1_0", "q_dot2_0"), sc.x0))
            pl.update(rtol=sc.rtol, atol=sc.atol)
            ref = {k: getattr(sc.reference, k) for k in _REF}
            ref["printed_reading"] = float(sc.reference.reading == "printed")
        else:
            c = {"h": sc.h, "d": sc.d_model, "wrap_angle": float(sc.wrap_angle), "Ts": sc.Ts}
            c["Q_11"], c["Q_22"], c["Q_33"] = sc.Q
            c["R_11"], c["R_22"] = sc.R
            c["v_max"], c["w_max"] = _unlimit(sc.u_max, 2)
            pl = {"d": sc.plant.d, "rtol": sc.rtol, "atol": sc.atol}
            pl.update(zip(("x_0", "y_0", "theta_0"), sc.x0))
            r = sc.reference
            ref = {"v_ref": r.v_ref, "w_ref": r.w_ref, "x_ref0": r.x0, "y_ref0": r.y0,
                   "theta_ref0": r.theta0, "offset_reading": float(r.reading == "offset"),
                   "d": r.d}
        out = {"experiment.stop": sc.t_final}
        for block, values in (("reference", ref), ("controller", c), ("plant", pl)):
            out.update({f"{block}.{k}": float(v) for k, v in values.items()})
        return out

    def groups(self) -> dict[str, Group]:
        """``payload``, ``friction`` and ``mismatch`` for the arm; none for the unicycle."""
        if self.kind != "arm":
            return {}
        from ..control.presets import MISMATCH

        def g(names: tuple[str, ...]) -> Group:
            return Group(tuple(f"plant.{n}" for n in names),
                         {"nominal": tuple(0.0 for _ in names),
                          "paper": tuple(float(getattr(MISMATCH, n)) for n in names)})

        return {"payload": g(("delta_m2", "delta_l2", "delta_I2")),
                "friction": g(("f_v", "f_c")),
                "mismatch": g(("delta_m2", "delta_l2", "delta_I2", "f_v", "f_c"))}

    def signal_names(self) -> list[str]:
        """Names of every recorded signal, as in the co-simulated system."""
        if self.kind == "arm":
            return [n for names in _ARM_COLUMNS.values() for n in names]
        return [n for names in _UNI_COLUMNS.values() for n in names] + _UNI_ERRORS

    def fmus(self) -> dict[str, Path]:
        """None: the core simulator runs no FMU."""
        return {}

    def run(self, parameters: Mapping[str, float], seed: int) -> RunResult:
        """Simulate the preset with ``parameters`` applied.

        Raises
        ------
        RunFailure
            When the simulator stops early (divergence, singular inertia), with the
            samples computed until then.
        """
        from ..control.simulate import simulate

        sc = self.scenario_for(parameters)
        res = simulate(sc)
        columns = _ARM_COLUMNS if self.kind == "arm" else _UNI_COLUMNS
        signals: dict[str, np.ndarray] = {}
        for col, names in columns.items():
            a = np.asarray(res.signals[col], dtype=float)
            a = a.reshape(a.shape[0], -1)
            for i, n in enumerate(names):
                signals[n] = a[:, i]
        if self.kind != "arm":
            err = np.asarray(res.signals["Z"]) - np.asarray(res.signals["Z_ref"])
            signals.update({n: err[:, i] for i, n in enumerate(_UNI_ERRORS)})
        info = {"plant_steps": int(res.plant_steps), "preset": self.preset}
        if res.error:
            # Rows after the failure were never computed (NaN): archive what was.
            first = signals["plant.q1" if self.kind == "arm" else "plant.x"]
            n = int(np.argmax(~np.isfinite(first))) if not np.isfinite(first).all() else first.size
            partial = RunResult(res.t[:n], {k: v[:n] for k, v in signals.items()},
                                {**info, "partial": True})
            raise RunFailure(f"simulation stopped at {res.error}", partial)
        return RunResult(res.t, signals, info)

    # --- mapping of parameters onto the scenario ------------------------------------------

    def scenario_for(self, parameters: Mapping[str, float]) -> Any:
        """The preset scenario with ``parameters`` applied."""
        p = {**self.parameters(), **{k: float(v) for k, v in parameters.items()}}
        c = {k.split(".", 1)[1]: v for k, v in p.items() if k.startswith("controller.")}
        pl = {k.split(".", 1)[1]: v for k, v in p.items() if k.startswith("plant.")}
        ref = {k.split(".", 1)[1]: v for k, v in p.items() if k.startswith("reference.")}
        sc = self.scenario
        common = {"t_final": p["experiment.stop"], "Ts": c["Ts"], "rtol": pl["rtol"],
                  "atol": pl["atol"], "h": c["h"]}
        if self.kind == "arm":
            return replace(
                sc,
                plant=replace(sc.plant, **{k: pl[k] for k in _PHYS + _PLANT_ONLY}),
                model=replace(sc.model, **{k: c[k] for k in _PHYS}),
                reference=replace(sc.reference, **{k: ref[k] for k in _REF},
                                  reading="printed" if ref["printed_reading"] else "bounded"),
                Q1=(c["Q1_11"], c["Q1_22"]), Q2=(c["Q2_11"], c["Q2_22"]),
                R=(c["R_11"], c["R_22"]),
                Q0=(c["Q0_11"], c["Q0_22"]) if c["integral"] else None,
                coefficients="printed" if c["printed_alpha"] else "exact",
                method="ping" if c["ping"] else "horizon",
                tau_max=_limit((c["tau_max1"], c["tau_max2"])),
                observer=bool(c["observer"]), theta=c["theta"],
                observer_substeps=int(c["observer_substeps"]) if float(c["observer_substeps"]).is_integer()
                else c["observer_substeps"],
                observer_interpolation="cubic" if c["observer_cubic"] else "linear",
                x_hat0=(c["q_hat0_1"], c["q_hat0_2"], c["q_dot_hat0_1"], c["q_dot_hat0_2"]),
                x0=(pl["q1_0"], pl["q2_0"], pl["q_dot1_0"], pl["q_dot2_0"]), **common)
        return replace(
            sc, plant=replace(sc.plant, d=pl["d"]), d_model=c["d"],
            Q=(c["Q_11"], c["Q_22"], c["Q_33"]), R=(c["R_11"], c["R_22"]),
            u_max=_limit((c["v_max"], c["w_max"])), wrap_angle=bool(c["wrap_angle"]),
            reference=replace(sc.reference, v_ref=ref["v_ref"], w_ref=ref["w_ref"],
                              x0=ref["x_ref0"], y0=ref["y_ref0"], theta0=ref["theta_ref0"],
                              reading="offset" if ref["offset_reading"] else "literal",
                              d=ref["d"]),
            x0=(pl["x_0"], pl["y_0"], pl["theta_0"]), **common)


def load(spec: Mapping[str, Any], base_dir: Path) -> CoreSystem:
    """The backend ``core``: ``{backend: core, preset: NAME}``."""
    unknown = set(spec) - {"backend", "preset"}
    if unknown:
        raise ValueError(f"unknown key(s) {', '.join(sorted(unknown))} (expected: preset)")
    if "preset" not in spec:
        raise ValueError("missing key 'preset'")
    return CoreSystem(str(spec["preset"]))


def spec_schema() -> dict[str, Any]:
    """JSON schema of the ``system`` mapping of the backend ``core``."""
    from ..control.presets import PRESETS

    return {
        "type": "object",
        "additionalProperties": False,
        "required": ["backend", "preset"],
        "properties": {"backend": {"const": "core"}, "preset": {"enum": sorted(PRESETS)}},
    }


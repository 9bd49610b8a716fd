"""Backend ``core``: a study's runs on the core's own closed-loop simulator.

Study file::

    system: {backend: core, preset: arm-mismatch-tight}

starts every run from the named preset (:mod:`taylor_npc.presets`) and applies the
run's parameters, flat scalars named after the paper's symbols:

Arm (Section 3.2)
    Law: ``h``, ``Q1``, ``Q2``, ``R``, ``Q0`` (each weight is that scalar times I2, as
    the paper states them), ``integral`` (1: integral action with Q0, 0: without),
    ``printed_alpha`` (1: the printed alpha_k of eq. (23), erratum 1), ``tau_max``
    (N m, both joints; ``inf``: no limit). Observer: ``observer`` (0/1), ``theta``
    (1/s). Physical parameters known to the controller and the plant: ``m1 m2 l1 l2
    lc1 lc2 I1 I2 g``. Mismatch, plant only: ``delta_m2 delta_l2 delta_I2 f_v f_c
    coulomb_width``. Reference: ``amplitude a xi w1 w2``. Initial state:
    ``q1_0 q2_0 q1_dot_0 q2_dot_0``. Simulation: ``Ts t_final rtol atol``.
    Groups: ``payload`` (delta_m2, delta_l2, delta_I2), ``friction`` (f_v, f_c) and
    ``mismatch`` (all five), each with levels ``nominal`` and ``paper``.
Unicycle (Section 3.1)
    ``h Q R`` (Q times I3, R times I2), ``d`` (plant), ``d_model`` (controller),
    ``v_max w_max`` (``inf``: no limit), ``wrap_angle`` (0/1), ``v_ref w_ref``,
    ``x_ref0 y_ref0 theta_ref0``, ``x0 y0 theta0``, ``Ts t_final rtol atol``.

Signals are named like the FMU variables of the co-simulated loop, prefixed by the
block that produces them: ``plant.q1``, ``reference.q1_ref``, ``controller.tau1``,
``controller.q1_hat``, ... (see :func:`signal_names`). The simulation is
deterministic; the seed is not used.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .backends import Group, RunFailure, RunResult, jsonable, register_backend

__all__ = ["CoreSystem"]

_ARM_PHYS = ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2", "g")
_ARM_PLANT_ONLY = ("delta_m2", "delta_l2", "delta_I2", "f_v", "f_c", "coulomb_width")
_ARM_REF = ("amplitude", "a", "xi", "w1", "w2")
_SIM = ("Ts", "t_final", "rtol", "atol")

_ARM_SIGNALS = {
    "plant": ["q1", "q2", "q1_dot", "q2_dot"],
    "reference": ["q1_ref", "q2_ref", "q1_dot_ref", "q2_dot_ref", "q1_ddot_ref", "q2_ddot_ref"],
    "controller": ["tau1", "tau2", "q1_hat", "q2_hat", "q1_dot_hat", "q2_dot_hat",
                   "e0_1", "e0_2"],
}
_UNI_SIGNALS = {
    "plant": ["x", "y", "theta", "e_r"],
    "reference": ["x_ref", "y_ref", "theta_ref", "x_dot_ref", "y_dot_ref", "theta_dot_ref"],
    "controller": ["v", "w"],
}
# Core simulator columns -> (block, names) in the order of the column's components.
_ARM_COLUMNS = {
    "q": ("plant", ["q1", "q2"]),
    "q_dot": ("plant", ["q1_dot", "q2_dot"]),
    "q_ref": ("reference", ["q1_ref", "q2_ref"]),
    "q_dot_ref": ("reference", ["q1_dot_ref", "q2_dot_ref"]),
    "q_ddot_ref": ("reference", ["q1_ddot_ref", "q2_ddot_ref"]),
    "tau": ("controller", ["tau1", "tau2"]),
    "x_hat": ("controller", ["q1_hat", "q2_hat", "q1_dot_hat", "q2_dot_hat"]),
    "e0": ("controller", ["e0_1", "e0_2"]),
}
_UNI_COLUMNS = {
    "Z": ("plant", ["x", "y", "theta"]),
    "e_r": ("plant", ["e_r"]),
    "Z_ref": ("reference", ["x_ref", "y_ref", "theta_ref"]),
    "Z_ref_dot": ("reference", ["x_dot_ref", "y_dot_ref", "theta_dot_ref"]),
    "U": ("controller", ["v", "w"]),
}


def _scalar(pair: Any) -> float:
    """The paper's weights are scalar multiples of I; a preset's diagonal must be too."""
    vals = [float(v) for v in pair]
    if any(v != vals[0] for v in vals):
        raise ValueError(f"diagonal {vals} is not a multiple of I")
    return vals[0]


def _lim(v: float) -> float | None:
    return None if math.isinf(v) else v


class CoreSystem:
    """A preset of the core simulator as a study :class:`~taylor_npc.backends.System`.

    Parameters
    ----------
    preset : str
        Name in :data:`taylor_npc.presets.PRESETS`.
    """

    def __init__(self, preset: str) -> None:
        from . import presets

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
            p = {"h": sc.h, "Q1": _scalar(sc.Q1), "Q2": _scalar(sc.Q2), "R": _scalar(sc.R),
                 "Q0": _scalar(sc.Q0) if sc.Q0 is not None else 1e4,
                 "integral": float(sc.Q0 is not None),
                 "printed_alpha": float(sc.coefficients == "printed"),
                 "tau_max": _scalar(sc.tau_max) if sc.tau_max is not None else math.inf,
                 "observer": float(sc.observer), "theta": sc.theta}
            p.update({k: getattr(sc.plant, k) for k in _ARM_PHYS + _ARM_PLANT_ONLY})
            p.update({k: getattr(sc.reference, k) for k in _ARM_REF})
            p.update(dict(zip(("q1_0", "q2_0", "q1_dot_0", "q2_dot_0"), sc.x0)))
        else:
            p = {"h": sc.h, "Q": _scalar(sc.Q), "R": _scalar(sc.R), "d": sc.plant.d,
                 "d_model": sc.d_model,
                 "v_max": sc.u_max[0] if sc.u_max and sc.u_max[0] is not None else math.inf,
                 "w_max": sc.u_max[1] if sc.u_max and sc.u_max[1] is not None else math.inf,
                 "wrap_angle": float(sc.wrap_angle),
                 "v_ref": sc.reference.v_ref, "w_ref": sc.reference.w_ref,
                 "x_ref0": sc.reference.x0, "y_ref0": sc.reference.y0,
                 "theta_ref0": sc.reference.theta0}
            p.update(dict(zip(("x0", "y0", "theta0"), sc.x0)))
        p.update({k: getattr(sc, k) for k in _SIM})
        return {k: float(v) for k, v in p.items()}

    def groups(self) -> dict[str, Group]:
        """``payload``, ``friction`` and ``mismatch`` for the arm; none for the unicycle."""
        if self.kind != "arm":
            return {}
        from .presets import MISMATCH

        def g(names: tuple[str, ...]) -> Group:
            return Group(names, {"nominal": tuple(0.0 for _ in names),
                                 "paper": tuple(float(getattr(MISMATCH, n)) for n in names)})

        return {"payload": g(("delta_m2", "delta_l2", "delta_I2")),
                "friction": g(("f_v", "f_c")),
                "mismatch": g(("delta_m2", "delta_l2", "delta_I2", "f_v", "f_c"))}

    def signal_names(self) -> list[str]:
        """``block.name`` of every recorded signal."""
        table = _ARM_SIGNALS if self.kind == "arm" else _UNI_SIGNALS
        return [f"{b}.{n}" for b, names in table.items() for n in names]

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
        from .simulate import simulate

        sc = self.scenario_for(parameters)
        res = simulate(sc)
        columns = _ARM_COLUMNS if self.kind == "arm" else _UNI_COLUMNS
        signals: dict[str, np.ndarray] = {}
        for col, (block, names) in columns.items():
            a = np.asarray(res.signals[col], dtype=float)
            a = a.reshape(a.shape[0], -1)
            for i, n in enumerate(names):
                signals[f"{block}.{n}"] = a[:, i]
        info = {"plant_steps": int(res.plant_steps), "preset": self.preset}
        if res.error:
            # Rows after the failure were never computed (NaN): archive what was.
            first = "plant.q1" if self.kind == "arm" else "plant.x"
            n = int(np.argmax(~np.isfinite(signals[first]))) if not np.isfinite(
                signals[first]).all() else signals[first].size
            partial = RunResult(res.t[:n], {k: v[:n] for k, v in signals.items()},
                                {**info, "partial": True})
            raise RunFailure(f"simulation stopped at {res.error}", partial)
        return RunResult(res.t, signals, info)

    # --- mapping of flat parameters onto the scenario -------------------------------------

    def scenario_for(self, parameters: Mapping[str, float]) -> Any:
        """The preset scenario with ``parameters`` applied."""
        from dataclasses import replace

        p = {**self.parameters(), **{k: float(v) for k, v in parameters.items()}}
        sc = self.scenario
        sim = {k: p[k] for k in _SIM}
        if self.kind == "arm":
            phys = {k: p[k] for k in _ARM_PHYS}
            plant = replace(sc.plant, **phys, **{k: p[k] for k in _ARM_PLANT_ONLY})
            model = replace(sc.model, **phys)
            reference = replace(sc.reference, **{k: p[k] for k in _ARM_REF})
            tau = _lim(p["tau_max"])
            return replace(
                sc, plant=plant, model=model, reference=reference, h=p["h"],
                Q1=(p["Q1"],) * 2, Q2=(p["Q2"],) * 2, R=(p["R"],) * 2,
                Q0=(p["Q0"],) * 2 if p["integral"] else None,
                coefficients="printed" if p["printed_alpha"] else "exact",
                tau_max=None if tau is None else (tau, tau),
                observer=bool(p["observer"]), theta=p["theta"],
                x0=(p["q1_0"], p["q2_0"], p["q1_dot_0"], p["q2_dot_0"]), **sim)
        u_max = (_lim(p["v_max"]), _lim(p["w_max"]))
        return replace(
            sc, plant=replace(sc.plant, d=p["d"]), d_model=p["d_model"], h=p["h"],
            Q=(p["Q"],) * 3, R=(p["R"],) * 2,
            u_max=None if u_max == (None, None) else u_max,
            wrap_angle=bool(p["wrap_angle"]),
            reference=replace(sc.reference, v_ref=p["v_ref"], w_ref=p["w_ref"], x0=p["x_ref0"],
                              y0=p["y_ref0"], theta0=p["theta_ref0"]),
            x0=(p["x0"], p["y0"], p["theta0"]), **sim)


def _load(spec: Mapping[str, Any], base_dir: Path) -> CoreSystem:
    unknown = set(spec) - {"backend", "preset"}
    if unknown:
        raise ValueError(f"unknown key(s) {', '.join(sorted(unknown))} (expected: preset)")
    if "preset" not in spec:
        raise ValueError("missing key 'preset'")
    return CoreSystem(str(spec["preset"]))


def _spec_schema() -> dict[str, Any]:
    from .presets import PRESETS

    return {
        "type": "object",
        "additionalProperties": False,
        "required": ["backend", "preset"],
        "properties": {"backend": {"const": "core"}, "preset": {"enum": sorted(PRESETS)}},
    }


register_backend("core", _load, _spec_schema())

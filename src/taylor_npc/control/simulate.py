"""Closed-loop simulation with no FMI: the reference for every co-simulation.

The controller runs at ``t_k = k Ts`` and its output is held (zero-order
hold); the plant is integrated between samples by
:class:`taylor_npc.control.plant.PlantIntegrator` (adaptive Dormand-Prince 5(4)
with tolerances from the scenario).  Row ``k`` of every signal holds the
values at ``t_k``: the state, the reference, the input computed at ``t_k``
and the controller's estimate used for it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import DivergenceError
from .scenarios import ArmScenario, UnicycleScenario

__all__ = ["SimResult", "simulate", "simulate_arm", "simulate_unicycle"]


@dataclass
class SimResult:
    """Time grid and named signals, each an array with one row per sample."""

    t: np.ndarray
    signals: dict[str, np.ndarray]
    scenario: object = None
    plant_steps: int = 0
    error: str | None = None
    info: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]


def _n_samples(t_final: float, Ts: float) -> int:
    n = t_final / Ts
    n_round = round(n)
    return n_round if abs(n - n_round) < 1e-9 * max(1.0, n) else math.floor(n)


def simulate_arm(sc: ArmScenario) -> SimResult:
    """Simulate an :class:`ArmScenario`; see the module docstring."""
    ctrl = sc.controller()
    plant = sc.plant_integrator()
    ref = sc.reference.sampler(sc.Ts)
    N = _n_samples(sc.t_final, sc.Ts)
    cols = {k: np.full((N + 1, w), np.nan) for k, w in
            (("q", 2), ("q_dot", 2), ("q_ref", 2), ("q_dot_ref", 2), ("q_ddot_ref", 2),
             ("tau", 2), ("x_hat", 4), ("e0", 2))}
    error = None
    k_done = -1
    try:
        for k in range(N + 1):
            x = plant.x
            q_ref, qd_ref, qdd_ref = ref.at(k)
            y = x[:2] if ctrl.observer else x
            e0_used = list(ctrl.e0)
            tau = ctrl.step(y, q_ref, qd_ref, qdd_ref)
            x_hat_used = list(ctrl.x_hat)
            row = (x[:2], x[2:], q_ref, qd_ref, qdd_ref, tau, x_hat_used, e0_used)
            for col, val in zip(cols.values(), row):
                col[k] = val
            k_done = k
            if k < N:
                plant.advance(tau, sc.Ts)
    except (DivergenceError, ValueError) as exc:  # keep what was computed
        error = f"t = {(k_done + 1) * sc.Ts:g}: {exc}"
    t = np.arange(N + 1) * sc.Ts
    return SimResult(t, cols, sc, plant.n_steps, error)


def simulate_unicycle(sc: UnicycleScenario) -> SimResult:
    """Simulate a :class:`UnicycleScenario`; see the module docstring."""
    ctrl = sc.controller()
    plant = sc.plant_integrator()
    N = _n_samples(sc.t_final, sc.Ts)
    cols = {k: np.full((N + 1, w), np.nan) for k, w in (("Z", 3), ("Z_ref", 3), ("Z_ref_dot", 3), ("U", 2))}
    error = None
    k_done = -1
    try:
        for k in range(N + 1):
            Z = plant.x
            Z_ref, Z_ref_dot = sc.reference.evaluate(k * sc.Ts)
            U = ctrl.step(Z, Z_ref, Z_ref_dot)
            for col, val in zip(cols.values(), (Z, Z_ref, Z_ref_dot, U)):
                col[k] = val
            k_done = k
            if k < N:
                plant.advance(U, sc.Ts)
    except (DivergenceError, ValueError) as exc:
        error = f"t = {(k_done + 1) * sc.Ts:g}: {exc}"
    cols["e_r"] = np.hypot(cols["Z"][:, 0] - cols["Z_ref"][:, 0], cols["Z"][:, 1] - cols["Z_ref"][:, 1])
    t = np.arange(N + 1) * sc.Ts
    return SimResult(t, cols, sc, plant.n_steps, error)


def simulate(sc: ArmScenario | UnicycleScenario) -> SimResult:
    """Simulate any scenario."""
    if isinstance(sc, ArmScenario):
        return simulate_arm(sc)
    if isinstance(sc, UnicycleScenario):
        return simulate_unicycle(sc)
    raise TypeError(f"not a scenario: {type(sc).__name__}")

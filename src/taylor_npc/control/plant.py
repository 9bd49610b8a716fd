"""A plant integrated accurately between communication points, input held.

Used by the core simulator and by the plant FMUs alike, so that both
integrate the same way (:func:`taylor_npc.control.integrators.dopri5_interval`).
"""

from __future__ import annotations

from typing import Callable, Sequence

from .errors import require_finite, require_positive
from .integrators import dopri5_interval

__all__ = ["PlantIntegrator"]


class PlantIntegrator:
    """State ``x`` of ``x_dot = rhs(x, u)`` advanced over intervals with ``u`` held.

    Parameters
    ----------
    rhs : callable ``(x, u) -> list``
        Right-hand side (e.g. :meth:`taylor_npc.control.arm_model.ArmModel.rhs`).
    x0 : sequence of float
        Initial state.
    rtol, atol : float
        Integrator tolerances per step.
    """

    def __init__(self, rhs: Callable, x0: Sequence[float], rtol: float = 1e-8, atol: float = 1e-10):
        self.rhs = rhs
        require_finite("x0", x0)
        self.x0 = [float(v) for v in x0]
        self.rtol = require_positive("rtol", rtol)
        self.atol = require_positive("atol", atol)
        self.reset()

    def reset(self) -> None:
        self.t = 0.0
        self.x = list(self.x0)
        self.h_hint = 0.0
        self.n_steps = 0

    def advance(self, u: Sequence[float], dt: float) -> list[float]:
        """Integrate over ``[t, t + dt]`` with ``u`` held; returns the new state."""
        require_finite("u", u)
        rhs = self.rhs
        u = list(u)
        x, self.h_hint, n = dopri5_interval(
            lambda t, x: rhs(x, u), self.t, self.x, self.t + dt, self.rtol, self.atol, self.h_hint
        )
        self.x = x
        self.t += dt
        self.n_steps += n
        return x

    def get_state(self) -> tuple:
        return (self.t, tuple(self.x), self.h_hint, self.n_steps)

    def set_state(self, state: tuple) -> None:
        self.t, x, self.h_hint, self.n_steps = state
        self.x = list(x)

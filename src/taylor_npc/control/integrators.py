"""Adaptive Dormand-Prince 5(4) integration over one sample interval.

The plant is integrated between controller samples with this routine, both
in the core simulator and inside the plant FMUs, so that a co-simulation
and the core's own closed loop integrate the same way.  Plain Python floats:
the states are 3 or 4 long, where numpy's per-call overhead dominates.
The step-size controller and coefficients follow Hairer, Norsett & Wanner,
Solving ODEs I, Sec. II.4 (the same tableau as scipy's RK45).
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

from .errors import DivergenceError, NonFiniteError

__all__ = ["dopri5_interval"]

# Dormand-Prince 5(4) tableau.
_C = (0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0)
_A = (
    (),
    (1 / 5,),
    (3 / 40, 9 / 40),
    (44 / 45, -56 / 15, 32 / 9),
    (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
    (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
)
_B = (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84)
# Error weights: B (5th order) minus the embedded 4th-order weights.
_E = (
    71 / 57600,
    0.0,
    -71 / 16695,
    71 / 1920,
    -17253 / 339200,
    22 / 525,
    -1 / 40,
)

(_A21,), (_A31, _A32), (_A41, _A42, _A43), (_A51, _A52, _A53, _A54), (_A61, _A62, _A63, _A64, _A65) = _A[1:]
_B1, _, _B3, _B4, _B5, _B6 = _B
_E1, _, _E3, _E4, _E5, _E6, _E7 = _E


def dopri5_interval(
    fun: Callable[[float, Sequence[float]], Sequence[float]],
    t0: float,
    y0: Sequence[float],
    t1: float,
    rtol: float,
    atol: float,
    h_try: float = 0.0,
    max_steps: int = 100_000,
    bound: float = 1e8,
) -> tuple[list[float], float, int]:
    """Integrate ``y' = fun(t, y)`` from t0 to t1 with error control.

    Parameters
    ----------
    fun : callable
        Right-hand side, returns a list of floats.
    t0, t1 : float
        Interval; the input of ``fun`` is held over it (zero-order hold).
    y0 : sequence of float
        State at t0.
    rtol, atol : float
        Tolerances of the local error per step (mixed, as in scipy).
    h_try : float
        Step size to try first (the previous interval's last accepted step
        suggestion); 0 chooses one from the interval length.
    bound : float
        A state entry larger than this in magnitude is taken as divergence.

    Returns
    -------
    y1 : list of float
        State at t1.
    h_next : float
        Step-size suggestion for the next interval.
    n_steps : int
        Accepted steps taken.
    """
    n = len(y0)
    t, y = t0, list(y0)
    span = t1 - t0
    h = min(h_try, span) if h_try > 0.0 else span
    k1 = fun(t, y)
    steps = 0
    h_next = h
    while t < t1:
        if steps >= max_steps:
            raise DivergenceError(f"integrator took more than {max_steps} steps at t = {t:g}")
        h_full = h
        last = t + h >= t1 - 1e-12 * span
        if last:
            h = t1 - t
        # Stages, unrolled (the sum() over stages dominated the cost).
        k2 = fun(t + _C[1] * h, [a + h * (_A21 * b1) for a, b1 in zip(y, k1)])
        k3 = fun(t + _C[2] * h, [a + h * (_A31 * b1 + _A32 * b2) for a, b1, b2 in zip(y, k1, k2)])
        k4 = fun(
            t + _C[3] * h,
            [a + h * (_A41 * b1 + _A42 * b2 + _A43 * b3) for a, b1, b2, b3 in zip(y, k1, k2, k3)],
        )
        k5 = fun(
            t + _C[4] * h,
            [a + h * (_A51 * b1 + _A52 * b2 + _A53 * b3 + _A54 * b4) for a, b1, b2, b3, b4 in zip(y, k1, k2, k3, k4)],
        )
        k6 = fun(
            t + h,
            [
                a + h * (_A61 * b1 + _A62 * b2 + _A63 * b3 + _A64 * b4 + _A65 * b5)
                for a, b1, b2, b3, b4, b5 in zip(y, k1, k2, k3, k4, k5)
            ],
        )
        y_new = [
            a + h * (_B1 * b1 + _B3 * b3 + _B4 * b4 + _B5 * b5 + _B6 * b6)
            for a, b1, b3, b4, b5, b6 in zip(y, k1, k3, k4, k5, k6)
        ]
        k7 = fun(t + h, y_new)
        err2 = 0.0
        for a, an, b1, b3, b4, b5, b6, b7 in zip(y, y_new, k1, k3, k4, k5, k6, k7):
            e = h * (_E1 * b1 + _E3 * b3 + _E4 * b4 + _E5 * b5 + _E6 * b6 + _E7 * b7)
            sc = atol + rtol * max(abs(a), abs(an))
            err2 += (e / sc) ** 2
        err = math.sqrt(err2 / n)
        if not math.isfinite(err):
            raise NonFiniteError(f"plant state became non-finite at t = {t:g}")
        if err <= 1.0:
            t = t1 if last else t + h
            y = y_new
            k1 = k7
            steps += 1
            if max(abs(v) for v in y) > bound:
                raise DivergenceError(f"plant state exceeded {bound:g} at t = {t:g}")
            factor = 5.0 if err == 0.0 else min(5.0, 0.9 * err**-0.2)
            if last:
                h_next = min(h_full, h * factor)
            else:
                h *= factor
        else:
            h *= max(0.2, 0.9 * err**-0.2)
            if h < 1e-14 * max(1.0, abs(t)):
                raise DivergenceError(f"integrator step size underflow at t = {t:g}")
    return y, h_next, steps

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
        Right-hand side, returns a sequence of floats.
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
    k1 = list(fun(t, y))
    steps = 0
    h_next = h
    while t < t1:
        if steps >= max_steps:
            raise DivergenceError(f"integrator took more than {max_steps} steps at t = {t:g}")
        h_full = h
        last = t + h >= t1 - 1e-12 * span
        if last:
            h = t1 - t
        k = [k1]
        for s in range(1, 6):
            a = _A[s]
            ys = [y[i] + h * sum(a[j] * k[j][i] for j in range(s)) for i in range(n)]
            k.append(list(fun(t + _C[s] * h, ys)))
        y_new = [y[i] + h * sum(_B[j] * k[j][i] for j in range(6)) for i in range(n)]
        k7 = list(fun(t + h, y_new))
        kk = k + [k7]
        err2 = 0.0
        for i in range(n):
            e = h * sum(_E[j] * kk[j][i] for j in range(7))
            sc = atol + rtol * max(abs(y[i]), abs(y_new[i]))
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

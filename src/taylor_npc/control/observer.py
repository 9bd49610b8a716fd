"""Gauthier's high-gain observer for the arm, eqs. (33)-(34).

Per joint ``z_i = [q_i, q_i_dot]``; the observer is

    z_hat' = A z_hat + H f(x_hat) + H P(q_hat) tau + S^-1 C^T (y - C z_hat)

with the correction sign of erratum 3 (``+`` with ``y - y_hat``; the printed
``-`` makes the error grow).  ``S_i(theta)`` solves (34),
``theta S + A^T S + S A = C^T C``, computed here with a Lyapunov solver; its
closed form gives ``S_i^-1 C_i^T = [2 theta, theta^2]``, so the linear part of
the error has a double eigenvalue at ``-theta``.

Sampled use: when the measurement ``y_k`` arrives at ``t_k`` the observer is
integrated over ``[t_(k-1), t_k]`` with RK4, the torque held as it was
applied (zero-order hold) and ``y`` interpolated linearly between
``y_(k-1)`` and ``y_k``, in enough sub-steps that ``theta * dt <= 0.25``.
The estimate at ``t_k`` thus uses ``y_k`` without a one-sample lag
(docs/derivation.md).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .arm_model import ArmModel, ArmParameters
from .errors import NonFiniteError, SingularMatrixError, require_finite, require_positive

__all__ = ["riccati_S", "observer_gain", "GauthierObserver"]

A_i = np.array([[0.0, 1.0], [0.0, 0.0]])
C_i = np.array([[1.0, 0.0]])


def riccati_S(theta: float) -> np.ndarray:
    """Solution ``S_i(theta)`` of eq. (34) for one joint."""
    theta = require_positive("theta", theta)
    # Eq. (34), theta S + A^T S + S A = C^T C, solved in closed form (erratum 3):
    # S_i = [[1/theta, -1/theta^2], [-1/theta^2, 2/theta^3]]. Exact, and no scipy at run
    # time; tests/test_observer.py checks it against scipy's Lyapunov solver.
    return np.array([[1.0 / theta, -1.0 / theta**2], [-1.0 / theta**2, 2.0 / theta**3]])


def observer_gain(theta: float) -> np.ndarray:
    """``S_i^-1 C_i^T`` (2-vector), the correction gain of (33)."""
    S = riccati_S(theta)
    return np.linalg.solve(S, C_i.T).ravel()


class GauthierObserver:
    """Eq. (33) for the two-link arm, on the nominal model.

    Parameters
    ----------
    model : ArmParameters
        Model used by the observer (its nominal part).
    theta : float
        High-gain factor of (34), 1/s.  The paper gives no value.
    x_hat0 : sequence of 4 floats
        Initial estimate ``[q1, q2, q1_dot, q2_dot]`` (paper: zeros).
    """

    def __init__(self, model: ArmParameters, theta: float, x_hat0: Sequence[float] = (0.0, 0.0, 0.0, 0.0)):
        self.theta = require_positive("theta", theta)
        self.L1, self.L2 = observer_gain(self.theta).tolist()
        self.model = ArmModel(model.nominal())
        require_finite("x_hat0", x_hat0)
        self.x_hat0 = [float(v) for v in x_hat0]

    def rhs(self, x_hat: Sequence[float], y: Sequence[float], tau: Sequence[float]) -> list[float]:
        """Eq. (33) in the coordinates ``x_hat = [q1, q2, q1_dot, q2_dot]``."""
        q1, q2, qd1, qd2 = x_hat
        M11, M12, M22, b1, b2 = self.model.terms(q1, q2, qd1, qd2)
        det = M11 * M22 - M12 * M12
        if not det > 0.0:
            if math.isnan(det):
                raise NonFiniteError(f"observer estimate became non-finite (q_hat = [{q1!r}, {q2!r}])")
            raise SingularMatrixError(f"inertia matrix M(q_hat) is singular (det = {det:g})")
        r1, r2 = tau[0] - b1, tau[1] - b2  # f + P tau = M^-1 (tau - C q_dot - G)
        d1, d2 = y[0] - q1, y[1] - q2
        L1, L2 = self.L1, self.L2
        return [
            qd1 + L1 * d1,
            qd2 + L1 * d2,
            (M22 * r1 - M12 * r2) / det + L2 * d1,
            (M11 * r2 - M12 * r1) / det + L2 * d2,
        ]

    def substeps(self, dt: float) -> int:
        return max(1, math.ceil(self.theta * dt / 0.25))

    def advance(
        self,
        x_hat: Sequence[float],
        y_start: Sequence[float],
        y_end: Sequence[float],
        tau: Sequence[float],
        dt: float,
    ) -> list[float]:
        """Integrate (33) over ``dt`` (RK4), ``tau`` held, ``y`` linear from ``y_start`` to ``y_end``."""
        n = self.substeps(dt)
        hstep = dt / n
        half, sixth = 0.5 * hstep, hstep / 6.0
        x0, x1, x2, x3 = x_hat
        f = self.rhs
        a1, a2 = y_start[0], y_start[1]
        s1, s2 = (y_end[0] - a1) / n, (y_end[1] - a2) / n  # change of y per sub-step
        # Classical RK4, unrolled for the 4 states (it runs once per sample inside the
        # controller FMU's doStep, where list comprehensions cost more than the algebra).
        for j in range(n):
            ya = (a1 + j * s1, a2 + j * s2)
            ym = (ya[0] + 0.5 * s1, ya[1] + 0.5 * s2)
            yb = (ya[0] + s1, ya[1] + s2)
            k0, k1, k2, k3 = f((x0, x1, x2, x3), ya, tau)
            b0, b1, b2, b3 = f((x0 + half * k0, x1 + half * k1, x2 + half * k2, x3 + half * k3), ym, tau)
            c0, c1, c2, c3 = f((x0 + half * b0, x1 + half * b1, x2 + half * b2, x3 + half * b3), ym, tau)
            d0, d1, d2, d3 = f((x0 + hstep * c0, x1 + hstep * c1, x2 + hstep * c2, x3 + hstep * c3), yb, tau)
            x0 += sixth * (k0 + 2.0 * b0 + 2.0 * c0 + d0)
            x1 += sixth * (k1 + 2.0 * b1 + 2.0 * c1 + d1)
            x2 += sixth * (k2 + 2.0 * b2 + 2.0 * c2 + d2)
            x3 += sixth * (k3 + 2.0 * b3 + 2.0 * c3 + d3)
        return [x0, x1, x2, x3]

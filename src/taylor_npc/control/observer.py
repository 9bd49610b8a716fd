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
from .errors import NonFiniteError, ParameterError, SingularMatrixError, require_finite, require_positive

__all__ = ["riccati_S", "observer_gain", "substeps_needed", "GauthierObserver", "INTERPOLATIONS"]

#: How the measurement is reconstructed between samples (docs/derivation.md, section 6).
INTERPOLATIONS = ("linear", "cubic")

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


def substeps_needed(theta: float, dt: float, fixed: float = 0) -> float:
    """RK4 sub-steps of (33) over a sample of ``dt``: ``fixed`` if > 0, else the fewest
    with ``theta dt / n <= 0.25``; a float, ``inf`` when ``theta dt`` overflows, so
    that the cost of a run can be judged before anything runs (common/limits.py)."""
    if fixed > 0:
        return float(fixed)
    x = theta * dt / 0.25
    return max(1.0, float(math.ceil(x))) if math.isfinite(x) else math.inf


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

    def __init__(self, model: ArmParameters, theta: float, x_hat0: Sequence[float] = (0.0, 0.0, 0.0, 0.0),
                 substeps: int = 0, interpolation: str = "linear"):
        self.theta = require_positive("theta", theta)
        self.L1, self.L2 = observer_gain(self.theta).tolist()
        self.model = ArmModel(model.nominal())
        require_finite("x_hat0", x_hat0)
        self.x_hat0 = [float(v) for v in x_hat0]
        if not (isinstance(substeps, (int, float)) and float(substeps).is_integer() and substeps >= 0):
            raise ParameterError(f"observer_substeps must be an integer >= 0, got {substeps!r}")
        self.fixed_substeps = int(substeps)
        if interpolation not in INTERPOLATIONS:
            raise ParameterError(f"observer interpolation must be one of {list(INTERPOLATIONS)}, "
                                 f"got {interpolation!r}")
        self.interpolation = interpolation

    @property
    def history(self) -> int:
        """Number of past measurements the interpolation of y uses (2 linear, 4 cubic)."""
        return 4 if self.interpolation == "cubic" else 2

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
        """RK4 sub-steps over ``dt``: ``observer_substeps`` if set, else ``theta dt / n <= 0.25``."""
        return int(substeps_needed(self.theta, dt, self.fixed_substeps))

    @staticmethod
    def measurement_polynomial(y_hist: Sequence[Sequence[float]], interpolation: str = "linear"):
        """Per joint, coefficients ``c`` of ``y(u) = c0 + c1 u + c2 u^2 + c3 u^3``, u in [0, 1].

        ``u = 0`` is the second-to-last sample of ``y_hist`` and ``u = 1`` the last.
        ``'linear'``: the line through those two; ``'cubic'``: the cubic through the last
        four (samples at u = -2, -1, 0, 1), all of them already measured (causal), whose
        interpolation error is O(Ts^4) instead of O(Ts^2).  With fewer than four samples
        the cubic falls back to the line.
        """
        out = []
        cubic = interpolation == "cubic" and len(y_hist) >= 4
        for j in range(2):
            if cubic:
                ym2, ym1, y0, y1 = (y_hist[i][j] for i in range(-4, 0))
                # Lagrange cubic on nodes -2, -1, 0, 1 in monomial form
                c1 = ym2 / 6.0 - ym1 + 0.5 * y0 + y1 / 3.0
                c2 = 0.5 * ym1 - y0 + 0.5 * y1
                c3 = -ym2 / 6.0 + 0.5 * ym1 - 0.5 * y0 + y1 / 6.0
                out.append((y0, c1, c2, c3))
            else:
                y0, y1 = y_hist[-2][j], y_hist[-1][j]
                out.append((y0, y1 - y0, 0.0, 0.0))
        return out

    def advance(
        self,
        x_hat: Sequence[float],
        y_start: Sequence[float],
        y_end: Sequence[float],
        tau: Sequence[float],
        dt: float,
    ) -> list[float]:
        """Integrate (33) over ``dt`` (RK4), ``tau`` held, ``y`` linear from ``y_start`` to ``y_end``."""
        return self.advance_polynomial(x_hat, self.measurement_polynomial([y_start, y_end]), tau, dt)

    def advance_history(self, x_hat: Sequence[float], y_hist: Sequence[Sequence[float]],
                        tau: Sequence[float], dt: float) -> list[float]:
        """Integrate (33) over the last period of ``y_hist`` with this observer's interpolation."""
        return self.advance_polynomial(
            x_hat, self.measurement_polynomial(y_hist, self.interpolation), tau, dt)

    def advance_polynomial(self, x_hat: Sequence[float], poly, tau: Sequence[float],
                           dt: float) -> list[float]:
        """Integrate (33) over ``dt`` (RK4 in :meth:`substeps` steps), ``tau`` held,
        ``y(u)`` the polynomial of :meth:`measurement_polynomial` with ``u = t / dt``."""
        n = self.substeps(dt)
        hstep = dt / n
        half, sixth = 0.5 * hstep, hstep / 6.0
        x0, x1, x2, x3 = x_hat
        f = self.rhs
        (p0, p1, p2, p3), (r0, r1, r2, r3) = poly

        def y_at(u: float) -> tuple[float, float]:
            return (p0 + u * (p1 + u * (p2 + u * p3)), r0 + u * (r1 + u * (r2 + u * r3)))

        inv = 1.0 / n
        # Classical RK4, unrolled for the 4 states (it runs once per sample inside the
        # controller FMU's doStep, where list comprehensions cost more than the algebra).
        for j in range(n):
            ya = y_at(j * inv)
            ym = y_at((j + 0.5) * inv)
            yb = y_at((j + 1) * inv)
            k0, k1, k2, k3 = f((x0, x1, x2, x3), ya, tau)
            b0, b1, b2, b3 = f((x0 + half * k0, x1 + half * k1, x2 + half * k2, x3 + half * k3), ym, tau)
            c0, c1, c2, c3 = f((x0 + half * b0, x1 + half * b1, x2 + half * b2, x3 + half * b3), ym, tau)
            d0, d1, d2, d3 = f((x0 + hstep * c0, x1 + hstep * c1, x2 + hstep * c2, x3 + hstep * c3), yb, tau)
            x0 += sixth * (k0 + 2.0 * b0 + 2.0 * c0 + d0)
            x1 += sixth * (k1 + 2.0 * b1 + 2.0 * c1 + d1)
            x2 += sixth * (k2 + 2.0 * b2 + 2.0 * c2 + d2)
            x3 += sixth * (k3 + 2.0 * b3 + 2.0 * c3 + d3)
        return [x0, x1, x2, x3]

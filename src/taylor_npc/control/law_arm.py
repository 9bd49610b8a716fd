"""The arm laws: (11) for cost (10) and (23) with integral action for cost (22).

Both read ``u = -M(x) P^-1 (sum_k alpha_k xi_k)`` with ``P = alpha_3 + M R M``
and ``xi = (e0, e1, e2, r)``, ``r = f(x) - q_ddot_ref`` where
``f = -M^-1 (C q_dot + G)`` is the nominal drift of (32).  Without integral
action ``alpha_0 = 0`` and the alpha_k are those of (11):
``alpha_1 = h^3/6 Q1``, ``alpha_2 = h^4/8 (Q1 + 2 Q2)``,
``alpha_3 = h^5/20 (Q1 + 4 Q2)``.  All coefficients come from
:mod:`taylor_npc.control.gains`.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .arm_model import ArmModel, ArmParameters
from .errors import ParameterError, SingularMatrixError, as_weight, require_finite, require_positive
from .gains import PRINTED_INTEGRAL_Q0, arm_coefficients, integral_coefficients
from .limits import Saturation

__all__ = ["ArmLaw", "arm_alphas"]

COEFFICIENTS = ("exact", "printed")
METHODS = ("horizon", "ping")


def arm_alphas(
    h: float,
    Q1: np.ndarray,
    Q2: np.ndarray,
    Q0: np.ndarray | None = None,
    coefficients: str = "exact",
    method: str = "horizon",
) -> dict[str, np.ndarray]:
    """The matrices ``alpha_0..alpha_3`` of (11) (Q0 None) or (23).

    Parameters
    ----------
    coefficients : {'exact', 'printed'}
        Q0 parts of (23): the exact minimiser of (22) (default), or the ones
        printed in the paper (erratum 1).  Without Q0 both are the same.
    method : {'horizon', 'ping'}
        Minimise over ``[0, h]`` (the paper) or only at ``T = h`` (Ping).
    """
    if coefficients not in COEFFICIENTS:
        raise ParameterError(f"coefficients must be one of {COEFFICIENTS}, got {coefficients!r}")
    if method not in METHODS:
        raise ParameterError(f"method must be one of {METHODS}, got {method!r}")
    ping = method == "ping"
    n = Q1.shape[0]
    if Q0 is None:
        a, _ = arm_coefficients(ping)
        out = {"alpha_0": np.zeros((n, n))}
        for k, name in (("e1", "alpha_1"), ("e2", "alpha_2"), ("r", "alpha_3")):
            out[name] = a[k]["Q1"](h) * Q1 + a[k]["Q2"](h) * Q2  # Eq. (11)
        return out
    alpha, _ = integral_coefficients(ping)
    out = {}
    for name, parts in alpha.items():
        q0 = PRINTED_INTEGRAL_Q0[name] if coefficients == "printed" and not ping else parts["Q0"]
        out[name] = q0(h) * Q0 + parts["Q1"](h) * Q1 + parts["Q2"](h) * Q2  # Eq. (23)
    return out


class ArmLaw:
    """Law (11), or (23) when ``Q0`` is given, for the two-link arm.

    Parameters
    ----------
    model : ArmParameters
        The model the controller knows (its nominal part is used: a
        controller knows neither mismatch nor friction).
    h : float
        Prediction horizon, s.
    Q1, Q2 : float, (2,) or (2, 2)
        Position and velocity weights of (10), positive definite.
    R : float, (2,) or (2, 2)
        Torque weight, positive semi-definite.
    Q0 : float, (2,), (2, 2) or None
        Weight of the integral error of (22); None for law (11).
    coefficients : {'exact', 'printed'}
        See :func:`arm_alphas`.
    method : {'horizon', 'ping'}
        See :func:`arm_alphas`.
    tau_max : (2,) sequence or None
        Torque saturation, N m, per joint.
    """

    def __init__(
        self,
        model: ArmParameters,
        h: float,
        Q1,
        Q2,
        R,
        Q0=None,
        coefficients: str = "exact",
        method: str = "horizon",
        tau_max: Sequence[float | None] | None = None,
    ):
        self.h = require_positive("h", h)
        self.Q1 = as_weight("Q1", Q1, 2, definite=True)
        self.Q2 = as_weight("Q2", Q2, 2, definite=True)
        self.R = as_weight("R", R, 2, definite=False)
        self.Q0 = None if Q0 is None else as_weight("Q0", Q0, 2, definite=True)
        self.coefficients = coefficients
        self.method = method
        self.alphas = arm_alphas(self.h, self.Q1, self.Q2, self.Q0, coefficients, method)
        self.model = ArmModel(model.nominal())
        self.saturation = Saturation(tau_max, 2, "tau_max")
        # Flattened row-major entries for the unrolled 2x2 evaluation below.
        self._a = tuple(tuple(self.alphas[k].ravel().tolist()) for k in ("alpha_0", "alpha_1", "alpha_2", "alpha_3"))
        self._R = tuple(self.R.ravel().tolist())

    @property
    def integral(self) -> bool:
        return self.Q0 is not None

    def torque(
        self,
        x: Sequence[float],
        q_ref: Sequence[float],
        qd_ref: Sequence[float],
        qdd_ref: Sequence[float],
        e0: Sequence[float] = (0.0, 0.0),
    ) -> list[float]:
        """Eq. (11) / (23) at state ``x = [q1, q2, q1_dot, q2_dot]``.

        Returns the saturated torque ``[tau1, tau2]``, N m.
        """
        q1, q2, qd1, qd2 = x
        M11, M12, M22, b1, b2 = self.model.terms(q1, q2, qd1, qd2)
        det = M11 * M22 - M12 * M12
        if not det > 0.0:
            raise SingularMatrixError(f"inertia matrix M(q) is singular (det = {det:g})")
        # r = f(x) - q_ddot_ref with f = -M^-1 (C q_dot + G), eq. (32)
        r1 = -(M22 * b1 - M12 * b2) / det - qdd_ref[0]
        r2 = -(M11 * b2 - M12 * b1) / det - qdd_ref[1]
        e11, e12 = q1 - q_ref[0], q2 - q_ref[1]
        e21, e22 = qd1 - qd_ref[0], qd2 - qd_ref[1]
        a0, a1, a2, a3 = self._a
        w1 = a1[0] * e11 + a1[1] * e12 + a2[0] * e21 + a2[1] * e22 + a3[0] * r1 + a3[1] * r2
        w2 = a1[2] * e11 + a1[3] * e12 + a2[2] * e21 + a2[3] * e22 + a3[2] * r1 + a3[3] * r2
        if e0 is not None:
            w1 += a0[0] * e0[0] + a0[1] * e0[1]
            w2 += a0[2] * e0[0] + a0[3] * e0[1]
        # P = alpha_3 + M R M (eq. (11) and P_bar of (23))
        R11, R12, R21, R22 = self._R
        RM11 = R11 * M11 + R12 * M12
        RM12 = R11 * M12 + R12 * M22
        RM21 = R21 * M11 + R22 * M12
        RM22 = R21 * M12 + R22 * M22
        P11 = a3[0] + M11 * RM11 + M12 * RM21
        P12 = a3[1] + M11 * RM12 + M12 * RM22
        P21 = a3[2] + M12 * RM11 + M22 * RM21
        P22 = a3[3] + M12 * RM12 + M22 * RM22
        dP = P11 * P22 - P12 * P21
        y1 = (P22 * w1 - P12 * w2) / dP
        y2 = (P11 * w2 - P21 * w1) / dP
        u1 = -(M11 * y1 + M12 * y2)  # u = -M P^-1 (...)
        u2 = -(M12 * y1 + M22 * y2)
        if not (u1 - u1 == 0.0 and u2 - u2 == 0.0):  # False for NaN and inf
            require_finite("tau", (u1, u2))
        if self.saturation.u_max is None:
            return [u1, u2]
        return self.saturation([u1, u2])

    def torque_numpy(self, x, q_ref, qd_ref, qdd_ref, e0=(0.0, 0.0)) -> np.ndarray:
        """The same law written with numpy matrices: the baseline of benchmarks/law.py."""
        x = np.asarray(x, dtype=float)
        M11, M12, M22, b1, b2 = self.model.terms(*x)
        M = np.array([[M11, M12], [M12, M22]])
        f = -np.linalg.solve(M, np.array([b1, b2]))
        a = self.alphas
        w = (
            a["alpha_0"] @ np.asarray(e0, dtype=float)
            + a["alpha_1"] @ (x[:2] - q_ref)
            + a["alpha_2"] @ (x[2:] - qd_ref)
            + a["alpha_3"] @ (f - qdd_ref)
        )
        P = a["alpha_3"] + M @ self.R @ M
        return -M @ np.linalg.solve(P, w)

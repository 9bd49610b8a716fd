"""Computed torque (feedback linearisation with PD or PID gains) for the two-link arm.

The peer an engineer would pick first for a rigid arm with a known model:

    tau = M(q) (q_ddot_ref - Ki e0 - Kp e1 - Kd e2) + C(q, q_dot) q_dot + G(q)

with ``e1 = q - q_ref``, ``e2 = q_dot - q_dot_ref`` and ``e0`` the integral of
``e1``.  On the nominal model the error obeys ``e1'' + Kd e1' + Kp e1 (+ Ki e0) = 0``.

Relation to the paper: law (11) with ``R = 0`` reads
``u = -M alpha_3^-1 (alpha_1 e1 + alpha_2 e2 + alpha_3 r)``, which is computed torque
with ``Kp = alpha_3^-1 alpha_1`` and ``Kd = alpha_3^-1 alpha_2``; with ``Q2 -> 0``
these are ``Kp = 10/(3 h^2)``, ``Kd = 5/(2 h)`` (paper notes, "Verified as printed").
:meth:`ComputedTorqueLaw.matching` derives the gains that way from the alpha_k of
:func:`taylor_npc.control.law_arm.arm_alphas` (with ``Q0``, law (23) gives ``Ki`` as well), so
that the comparison isolates the paper's one extra ingredient, the torque weight R.

References
----------
Spong, M. W., Hutchinson, S. and Vidyasagar, M. (2006), *Robot Modeling and Control*,
Wiley, Section 8.3 (inverse dynamics / computed torque).
Paper, eqs. (11), (23), (31).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..control.arm_model import ArmModel, ArmParameters
from ..control.errors import ParameterError, SingularMatrixError, as_weight, require_finite, require_positive
from ..control.law_arm import arm_alphas
from ..control.limits import Saturation

__all__ = ["ComputedTorqueLaw"]


class ComputedTorqueLaw:
    """Computed torque on the nominal model, with optional integral action.

    Parameters
    ----------
    model : ArmParameters
        The model the controller knows (its nominal part is used).
    Kp, Kd : float, (2,) or (2, 2)
        Position and velocity gains, 1/s^2 and 1/s, positive definite.
    Ki : float, (2,), (2, 2) or None
        Integral gain, 1/s^3; None for the PD law.
    tau_max : (2,) sequence or None
        Torque saturation, N m, per joint.

    Notes
    -----
    The same calling convention as :class:`taylor_npc.control.law_arm.ArmLaw`
    (:meth:`torque` and :attr:`integral`), so the sampled controller, the observer
    and the FMU adapter are shared.
    """

    def __init__(self, model: ArmParameters, Kp, Kd, Ki=None,
                 tau_max: Sequence[float | None] | None = None):
        self.Kp = as_weight("Kp", Kp, 2, definite=True)
        self.Kd = as_weight("Kd", Kd, 2, definite=True)
        self.Ki = None if Ki is None else as_weight("Ki", Ki, 2, definite=False)
        self.model = ArmModel(model.nominal())
        self.saturation = Saturation(tau_max, 2, "tau_max")
        self._Kp = tuple(self.Kp.ravel().tolist())
        self._Kd = tuple(self.Kd.ravel().tolist())
        self._Ki = None if self.Ki is None else tuple(self.Ki.ravel().tolist())

    @classmethod
    def matching(cls, model: ArmParameters, h: float, Q1=1.0, Q0=None,
                 tau_max: Sequence[float | None] | None = None) -> "ComputedTorqueLaw":
        """The limit ``R = 0``, ``Q2 -> 0`` of law (11) (``Q0`` None) or (23).

        ``K_k = alpha_3^-1 alpha_k`` with the exact alpha_k at ``Q2 = 0``; without
        ``Q0`` these are ``Kp = 10/(3 h^2)``, ``Kd = 5/(2 h)`` whatever ``Q1``.
        """
        h = require_positive("h", h)
        Q1 = as_weight("Q1", Q1, 2, definite=True)
        Q0 = None if Q0 is None else as_weight("Q0", Q0, 2, definite=True)
        a = arm_alphas(h, Q1, np.zeros((2, 2)), Q0)
        K = {k: np.linalg.solve(a["alpha_3"], a[k]) for k in ("alpha_0", "alpha_1", "alpha_2")}
        return cls(model, _sym(K["alpha_1"]), _sym(K["alpha_2"]),
                   None if Q0 is None else _sym(K["alpha_0"]), tau_max)

    @property
    def integral(self) -> bool:
        return self.Ki is not None

    def torque(
        self,
        x: Sequence[float],
        q_ref: Sequence[float],
        qd_ref: Sequence[float],
        qdd_ref: Sequence[float],
        e0: Sequence[float] | None = (0.0, 0.0),
    ) -> list[float]:
        """Computed torque at state ``x = [q1, q2, q1_dot, q2_dot]``, saturated, N m."""
        q1, q2, qd1, qd2 = x
        M11, M12, M22, b1, b2 = self.model.terms(q1, q2, qd1, qd2)
        if not M11 * M22 - M12 * M12 > 0.0:
            raise SingularMatrixError("inertia matrix M(q) is singular")
        e11, e12 = q1 - q_ref[0], q2 - q_ref[1]
        e21, e22 = qd1 - qd_ref[0], qd2 - qd_ref[1]
        p, d = self._Kp, self._Kd
        v1 = qdd_ref[0] - p[0] * e11 - p[1] * e12 - d[0] * e21 - d[1] * e22
        v2 = qdd_ref[1] - p[2] * e11 - p[3] * e12 - d[2] * e21 - d[3] * e22
        if self._Ki is not None and e0 is not None:
            i = self._Ki
            v1 -= i[0] * e0[0] + i[1] * e0[1]
            v2 -= i[2] * e0[0] + i[3] * e0[1]
        u1 = M11 * v1 + M12 * v2 + b1  # M v + C q_dot + G
        u2 = M12 * v1 + M22 * v2 + b2
        if not (u1 - u1 == 0.0 and u2 - u2 == 0.0):  # False for NaN and inf
            require_finite("tau", (u1, u2))
        if self.saturation.u_max is None:
            return [u1, u2]
        return self.saturation([u1, u2])


def _sym(K: np.ndarray) -> np.ndarray:
    """alpha_3^-1 alpha_k: symmetric when Q0 and Q1 commute (diagonal weights)."""
    if np.abs(K - K.T).max() > 1e-9 * np.abs(K).max():
        raise ParameterError("Q0 and Q1 must commute (e.g. both diagonal) for a "
                             "computed-torque equivalent of law (23)")
    return 0.5 * (K + K.T)

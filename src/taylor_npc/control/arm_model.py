"""The two-link rigid robot arm, eq. (31), with M, C, G of Section 3.2.

State ``x = [q1, q2, q1_dot, q2_dot]`` (eq. (32)), input ``tau = [tau1, tau2]``.
Angles are measured from the horizontal (gravity enters through cos q1).

Modelling decisions the paper leaves open (docs/derivation.md, errata 4 and 5):

* Friction is viscous plus Coulomb, ``F_r = f_v q_dot + f_c sign(q_dot)``; the
  sign is smoothed as ``tanh(q_dot / coulomb_width)`` so that an ODE
  integrator sees a Lipschitz right-hand side.  ``coulomb_width`` is a
  parameter (rad/s).
* A change of length ``delta_l2`` of link 2 moves its centre of mass by
  ``delta_l2 / 2`` (a uniform link has ``lc2 = l2 / 2``); ``l2`` itself does
  not enter M, C, G.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from .errors import NonFiniteError, ParameterError, SingularMatrixError, require_nonnegative, require_positive

__all__ = ["ArmParameters", "ArmModel", "dynamics", "inertia", "coriolis", "gravity", "friction"]


@dataclass(frozen=True)
class ArmParameters:
    """Physical parameters (Table 1), mismatch terms and friction (Section 3.2).

    All defaults are the paper's nominal values; the mismatch and friction
    terms default to zero (the matched case).
    """

    m1: float = 10.0  # kg
    m2: float = 5.0  # kg
    l1: float = 1.0  # m
    l2: float = 1.0  # m
    lc1: float = 0.5  # m
    lc2: float = 0.5  # m
    I1: float = 10.0 / 12.0  # kg m^2
    I2: float = 5.0 / 12.0  # kg m^2
    g: float = 9.81  # m/s^2
    delta_m2: float = 0.0  # kg, unknown payload mass on link 2
    delta_l2: float = 0.0  # m, change of length of link 2
    delta_I2: float = 0.0  # kg m^2, change of inertia of link 2
    f_v: float = 0.0  # N m s/rad, viscous friction (the paper's f)
    f_c: float = 0.0  # N m, Coulomb friction (the paper's f_bar)
    coulomb_width: float = 0.01  # rad/s, width of the smoothed sign()

    def __post_init__(self) -> None:
        for name in ("m1", "l1", "l2", "lc1", "g", "coulomb_width"):
            require_positive(name, getattr(self, name))
        for name in ("lc2", "I1", "I2", "f_v", "f_c"):
            require_nonnegative(name, getattr(self, name))
        for name in ("delta_m2", "delta_l2", "delta_I2"):
            if not math.isfinite(getattr(self, name)):
                raise ParameterError(f"{name} must be finite, got {getattr(self, name)!r}")
        if self.m2_eff <= 0.0:
            raise ParameterError(f"m2 + delta_m2 must be > 0, got {self.m2_eff}")
        if self.I2_eff < 0.0:
            raise ParameterError(f"I2 + delta_I2 must be >= 0, got {self.I2_eff}")

    @property
    def m2_eff(self) -> float:
        return self.m2 + self.delta_m2

    @property
    def lc2_eff(self) -> float:
        return self.lc2 + 0.5 * self.delta_l2  # erratum 5: uniform link

    @property
    def l2_eff(self) -> float:
        return self.l2 + self.delta_l2

    @property
    def I2_eff(self) -> float:
        return self.I2 + self.delta_I2

    def nominal(self) -> "ArmParameters":
        """The model a controller knows: no mismatch, no friction."""
        return replace(self, delta_m2=0.0, delta_l2=0.0, delta_I2=0.0, f_v=0.0, f_c=0.0)

    @classmethod
    def names(cls) -> list[str]:
        return [f.name for f in fields(cls)]


class ArmModel:
    """Fast evaluation of M(q), C(q, q_dot) q_dot + G(q) in plain floats.

    The 2x2 structure is unrolled: for this size plain floats are about 20
    times faster than numpy (benchmarks/law.py).
    """

    __slots__ = ("params", "k1", "k2", "k3", "g1", "g2", "f_v", "f_c", "width")

    def __init__(self, params: ArmParameters):
        p = params
        m2, lc2, I2 = p.m2_eff, p.lc2_eff, p.I2_eff
        self.params = p
        # M11 = k1 + 2 k2 cos q2, M12 = k3 + k2 cos q2, M22 = k3
        self.k1 = p.m1 * p.lc1**2 + m2 * lc2**2 + m2 * p.l1**2 + p.I1 + I2
        self.k2 = m2 * p.l1 * lc2
        self.k3 = m2 * lc2**2 + I2
        self.g1 = (p.m1 * p.lc1 + m2 * p.l1) * p.g
        self.g2 = m2 * lc2 * p.g
        self.f_v, self.f_c, self.width = p.f_v, p.f_c, p.coulomb_width

    def terms(self, q1: float, q2: float, qd1: float, qd2: float):
        """``(M11, M12, M22, b1, b2)`` with ``b = C(q, q_dot) q_dot + G(q)``."""
        c2 = math.cos(q2)
        hs = self.k2 * math.sin(q2)
        c12 = math.cos(q1 + q2)
        M11 = self.k1 + 2.0 * self.k2 * c2
        M12 = self.k3 + self.k2 * c2
        # C11 = -h qd2, C12 = -h (qd1 + qd2), C21 = h qd1, C22 = 0, h = m2 l1 lc2 sin q2
        b1 = -hs * (2.0 * qd1 * qd2 + qd2 * qd2) + self.g1 * math.cos(q1) + self.g2 * c12
        b2 = hs * qd1 * qd1 + self.g2 * c12
        return M11, M12, self.k3, b1, b2

    def rhs(self, x, tau) -> list[float]:
        """Eq. (31) solved for q_ddot: ``M q_ddot = tau - C q_dot - G - F_r``."""
        q1, q2, qd1, qd2 = x
        M11, M12, M22, b1, b2 = self.terms(q1, q2, qd1, qd2)
        if self.f_v or self.f_c:
            w = self.width
            b1 += self.f_v * qd1 + self.f_c * math.tanh(qd1 / w)
            b2 += self.f_v * qd2 + self.f_c * math.tanh(qd2 / w)
        det = M11 * M22 - M12 * M12
        if not det > 0.0:
            if math.isnan(det):  # parameters are validated finite: the state is not
                raise NonFiniteError(f"arm state became non-finite (q = [{q1!r}, {q2!r}]): "
                                     "the plant diverged")
            raise SingularMatrixError(f"inertia matrix M(q) is singular (det = {det:g})")
        r1 = tau[0] - b1
        r2 = tau[1] - b2
        return [qd1, qd2, (M22 * r1 - M12 * r2) / det, (M11 * r2 - M12 * r1) / det]


def inertia(q, params: ArmParameters) -> np.ndarray:
    """M(q), Section 3.2 (with M21 = M12, l1 for the printed L1; erratum 5)."""
    M11, M12, M22, _, _ = ArmModel(params).terms(q[0], q[1], 0.0, 0.0)
    return np.array([[M11, M12], [M12, M22]])


def coriolis(q, q_dot, params: ArmParameters) -> np.ndarray:
    """C(q, q_dot), Section 3.2."""
    p = params
    hs = p.m2_eff * p.l1 * p.lc2_eff * math.sin(q[1])
    return np.array([[-hs * q_dot[1], -hs * (q_dot[0] + q_dot[1])], [hs * q_dot[0], 0.0]])


def gravity(q, params: ArmParameters) -> np.ndarray:
    """G(q), Section 3.2."""
    m = ArmModel(params)
    c12 = math.cos(q[0] + q[1])
    return np.array([m.g1 * math.cos(q[0]) + m.g2 * c12, m.g2 * c12])


def friction(q_dot, params: ArmParameters) -> np.ndarray:
    """F_r = f_v q_dot + f_c tanh(q_dot / coulomb_width) (erratum 4)."""
    qd = np.asarray(q_dot, dtype=float)
    return params.f_v * qd + params.f_c * np.tanh(qd / params.coulomb_width)


def dynamics(t: float, x, u, params: ArmParameters) -> np.ndarray:
    """``x_dot = f(t, x, u, params)`` for the arm, eq. (31)-(32)."""
    return np.array(ArmModel(params).rhs(x, u))

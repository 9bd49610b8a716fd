"""The unicycle law (30): law (7) with relative degree 1 in x, y, theta and f = 0."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .errors import as_weight, require_finite, require_positive
from .gains import general_gains
from .limits import Saturation

__all__ = ["UnicycleLaw", "printed_law_30"]


class UnicycleLaw:
    """Law (30) with gains from :func:`taylor_npc.control.gains.general_gains`.

    ``U = -(G^T Gamma G + R)^-1 G^T (K e - V_1 Z_ref_dot)`` with
    ``K = h^2/2 Q``, ``Gamma = V_1 = h^3/3 Q`` for r = (1, 1, 1); G is 3 x 2,
    so R > 0 keeps the 2 x 2 matrix invertible (erratum 7).

    Parameters
    ----------
    h : float
        Prediction horizon, s (paper: 0.01).
    Q : float, (3,) or (3, 3)
        Weight on (x, y, theta) errors (paper: 1e4 I3).
    R : float, (2,) or (2, 2)
        Weight on (v, w) (paper: 1e-7 I2).
    d : float
        Off-axis distance of the model, m.
    u_max : (2,) sequence or None
        Saturation of (v, w).
    wrap_angle : bool
        Wrap the heading error into (-pi, pi].  The paper uses the raw error
        (default False).
    """

    def __init__(
        self,
        h: float,
        Q,
        R,
        d: float = 0.5,
        u_max: Sequence[float | None] | None = None,
        wrap_angle: bool = False,
    ):
        self.h = require_positive("h", h)
        self.Q = as_weight("Q", Q, 3, definite=True)
        self.R = as_weight("R", R, 2, definite=False)
        self.d = float(d)
        K, Gamma, V = general_gains(self.h, self.Q, [1, 1, 1])
        self.K, self.Gamma, self.V1 = K, Gamma, V[0]
        self._K = tuple(K.ravel().tolist())
        self._Ga = tuple(Gamma.ravel().tolist())
        self._V = tuple(V[0].ravel().tolist())
        self._R = tuple(self.R.ravel().tolist())
        self.saturation = Saturation(u_max, 2, "u_max")
        self.wrap_angle = bool(wrap_angle)

    def control(self, Z: Sequence[float], Z_ref: Sequence[float], Z_ref_dot: Sequence[float]) -> list[float]:
        """Eq. (30): ``U = [v, w]`` for pose ``Z`` and reference ``Z_ref``, ``Z_ref_dot``."""
        e = [Z[0] - Z_ref[0], Z[1] - Z_ref[1], Z[2] - Z_ref[2]]
        if self.wrap_angle:
            e[2] = math.remainder(e[2], 2.0 * math.pi)
        c, s = math.cos(Z[2]), math.sin(Z[2])
        d = self.d
        # G(theta) of eq. (28) by columns: g1 = (c, s, 0), g2 = (-d s, d c, 1)
        g21, g22 = -d * s, d * c
        K11, K12, K13, K21, K22, K23, K31, K32, K33 = self._K
        V11, V12, V13, V21, V22, V23, V31, V32, V33 = self._V
        A11, A12, A13, A21, A22, A23, A31, A32, A33 = self._Ga
        e1, e2, e3 = e
        zr1, zr2, zr3 = Z_ref_dot
        # w = K e - V1 Z_ref_dot  (c_1 = f - x_ref_dot = -Z_ref_dot)
        w1 = K11 * e1 + K12 * e2 + K13 * e3 - V11 * zr1 - V12 * zr2 - V13 * zr3
        w2 = K21 * e1 + K22 * e2 + K23 * e3 - V21 * zr1 - V22 * zr2 - V23 * zr3
        w3 = K31 * e1 + K32 * e2 + K33 * e3 - V31 * zr1 - V32 * zr2 - V33 * zr3
        # Gamma G, then H = G^T Gamma G + R
        a1, a2, a3 = A11 * c + A12 * s, A21 * c + A22 * s, A31 * c + A32 * s
        b1 = A11 * g21 + A12 * g22 + A13
        b2 = A21 * g21 + A22 * g22 + A23
        b3 = A31 * g21 + A32 * g22 + A33
        R11, R12, R21, R22 = self._R
        H11 = c * a1 + s * a2 + R11
        H12 = c * b1 + s * b2 + R12
        H21 = g21 * a1 + g22 * a2 + a3 + R21
        H22 = g21 * b1 + g22 * b2 + b3 + R22
        rhs0 = c * w1 + s * w2
        rhs1 = g21 * w1 + g22 * w2 + w3
        det = H11 * H22 - H12 * H21
        u = [-(H22 * rhs0 - H12 * rhs1) / det, -(H11 * rhs1 - H21 * rhs0) / det]
        require_finite("U", u)
        return self.saturation(u)


def printed_law_30(h: float, Q: np.ndarray, R: np.ndarray, d: float, Z, Z_ref, Z_ref_dot) -> np.ndarray:
    """Eq. (30) exactly as printed, in numpy (the reference the fast law is tested against)."""
    Gm = np.array(
        [[math.cos(Z[2]), -d * math.sin(Z[2])], [math.sin(Z[2]), d * math.cos(Z[2])], [0.0, 1.0]]
    )
    e = np.asarray(Z) - np.asarray(Z_ref)
    A = h**3 / 3 * Gm.T @ Q @ Gm + R
    return -np.linalg.solve(A, Gm.T @ Q @ (h**2 / 2 * e - h**3 / 3 * np.asarray(Z_ref_dot)))

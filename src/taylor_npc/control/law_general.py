"""The multivariable affine law (7) and Ping's one-step law, for any relative degrees.

For ``x_dot = f(x) + g(x) u`` with relative degree ``r_i`` in state i the
prediction (5) is ``e(t+T) = e + sum_k D_k(T) c_k + Lambda(T) W u`` with
``c_k = L_f^{k-1} f - x_ref^{(k)}`` and cost (6) gives law (7):

    u = -(W^T Gamma W + R)^-1 W^T (K e + sum_k V_k c_k).

Ping (1995) minimises the one-step error ``e(t+h)`` instead of its integral;
its law has the same form with the integrands evaluated at ``T = h``.
"""

from __future__ import annotations

from math import factorial
from typing import Sequence

import numpy as np

from .errors import ParameterError, as_weight, require_positive
from .gains import general_gains

__all__ = ["GeneralLaw", "ping_gains"]


def ping_gains(h: float, Q: np.ndarray, r: Sequence[int]):
    """K, Gamma, V of Ping's one-step law (the integrands of (7) at T = h)."""
    lam = np.array([h**ri / factorial(ri) for ri in r])
    Q = np.asarray(Q, dtype=float)
    K = lam[:, None] * Q
    Gamma = lam[:, None] * Q * lam[None, :]
    V = []
    for k in range(1, max(r) + 1):
        dk = np.array([h**k / factorial(k) if k <= ri else 0.0 for ri in r])
        V.append(lam[:, None] * Q * dk[None, :])
    return K, Gamma, V


class GeneralLaw:
    """Law (7) (``method='horizon'``) or Ping's law (``method='ping'``).

    Parameters
    ----------
    h : float
        Prediction horizon, s.
    Q : float, (n,) or (n, n)
        State weight of (6), positive definite.
    R : float, (m,) or (m, m)
        Input weight, positive semi-definite; needed > 0 when W is not
        square (erratum 7).
    r : sequence of int
        Relative degree of each state.
    m : int
        Number of inputs.
    method : {'horizon', 'ping'}
    """

    def __init__(self, h: float, Q, R, r: Sequence[int], m: int, method: str = "horizon"):
        self.h = require_positive("h", h)
        self.r = [int(ri) for ri in r]
        if any(ri < 1 for ri in self.r):
            raise ParameterError(f"relative degrees must be >= 1, got {self.r}")
        n = len(self.r)
        self.Q = as_weight("Q", Q, n, definite=True)
        self.R = as_weight("R", R, m, definite=False)
        if method == "horizon":
            self.K, self.Gamma, self.V = general_gains(self.h, self.Q, self.r)  # Eq. (7)
        elif method == "ping":
            self.K, self.Gamma, self.V = ping_gains(self.h, self.Q, self.r)
        else:
            raise ParameterError(f"method must be 'horizon' or 'ping', got {method!r}")
        self.method = method

    def control(self, e: np.ndarray, W: np.ndarray, c: Sequence[np.ndarray]) -> np.ndarray:
        """Eq. (7).

        Parameters
        ----------
        e : (n,) array
            Tracking error ``x - x_ref``.
        W : (n, m) array
            Decoupling matrix ``W(x)`` of (4).
        c : sequence of (n,) arrays
            ``c[k-1] = L_f^{k-1} f - x_ref^{(k)}``, k = 1..max(r).
        """
        rhs = self.K @ e + sum(Vk @ ck for Vk, ck in zip(self.V, c))
        H = W.T @ self.Gamma @ W + self.R
        return -np.linalg.solve(H, W.T @ rhs)

"""Kinematic unicycle with an off-axis point, eq. (28).

State ``Z = [x, y, theta]``, input ``U = [v, w]``; ``Z_dot = G(theta) U``
(the affine form (2) with f = 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import require_nonnegative

__all__ = ["UnicycleParameters", "G", "dynamics"]


@dataclass(frozen=True)
class UnicycleParameters:
    """Off-axis distance ``d`` of eq. (28), metres (paper: 0.5 m)."""

    d: float = 0.5

    def __post_init__(self) -> None:
        require_nonnegative("d", self.d)


def G(theta: float, d: float) -> np.ndarray:
    """Input matrix ``G(theta)`` of eq. (28), 3 x 2."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -d * s], [s, d * c], [0.0, 1.0]])


def rhs(x, u, d: float) -> list[float]:
    """Eq. (28) in plain floats."""
    c, s = math.cos(x[2]), math.sin(x[2])
    v, w = u[0], u[1]
    return [v * c - d * w * s, v * s + d * w * c, w]


def dynamics(t: float, x, u, params: UnicycleParameters) -> np.ndarray:
    """``x_dot = f(t, x, u, params)`` for the unicycle, eq. (28)."""
    return np.array(rhs(x, u, params.d))

"""Validation of user-supplied values, with messages that name the variable."""

from __future__ import annotations

import math
from typing import Iterable

import numpy as np

__all__ = [
    "TaylorNPCError",
    "ParameterError",
    "NonFiniteError",
    "SingularMatrixError",
    "DivergenceError",
    "require_positive",
    "require_nonnegative",
    "require_finite",
    "as_weight",
]


class TaylorNPCError(ValueError):
    """Base class: a value the product cannot work with."""


class ParameterError(TaylorNPCError):
    """A parameter out of its domain (h <= 0, a non-positive-definite weight...)."""


class NonFiniteError(TaylorNPCError):
    """An input or state that is NaN or infinite."""


class SingularMatrixError(TaylorNPCError):
    """A matrix that must be inverted is singular (e.g. the inertia M(q))."""


class DivergenceError(TaylorNPCError):
    """A simulated state left every sensible bound."""


def require_positive(name: str, value: float) -> float:
    """Return ``float(value)`` or raise ParameterError naming ``name``."""
    v = float(value)
    if not (v > 0.0 and math.isfinite(v)):
        raise ParameterError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def require_nonnegative(name: str, value: float) -> float:
    """Return ``float(value)`` or raise ParameterError naming ``name``."""
    v = float(value)
    if not (v >= 0.0 and math.isfinite(v)):
        raise ParameterError(f"{name} must be a finite number >= 0, got {value!r}")
    return v


def require_finite(name: str, values: Iterable[float]) -> None:
    """Raise NonFiniteError naming ``name`` if any entry is NaN or infinite."""
    if all(map(math.isfinite, values)):  # fast path: called several times per sample
        return
    for i, v in enumerate(values):
        if not math.isfinite(v):
            raise NonFiniteError(f"{name}[{i}] is not finite ({v!r})")


def as_weight(name: str, W, n: int, *, definite: bool) -> np.ndarray:
    """A symmetric ``n x n`` weight from a scalar, a diagonal or a full matrix.

    Parameters
    ----------
    name : str
        The paper's symbol (``"Q1"``, ``"R"``...), used in messages.
    W : float, sequence of n floats, or (n, n) array
        A scalar means ``W * I``; a vector means ``diag(W)``.
    n : int
        Dimension.
    definite : bool
        True: positive definite required (Q); False: semi-definite (R).
    """
    W = np.asarray(W, dtype=float)
    if W.ndim == 0:
        W = float(W) * np.eye(n)
    elif W.ndim == 1:
        if W.shape != (n,):
            raise ParameterError(f"{name} must have {n} diagonal entries, got {W.shape[0]}")
        W = np.diag(W)
    if W.shape != (n, n):
        raise ParameterError(f"{name} must be {n}x{n}, got shape {W.shape}")
    if not np.all(np.isfinite(W)):
        raise ParameterError(f"{name} has a non-finite entry")
    if np.abs(W - W.T).max() > 1e-12 * np.abs(W).max():
        raise ParameterError(f"{name} must be symmetric")
    eig = np.linalg.eigvalsh(W)
    if definite and eig.min() <= 0.0:
        raise ParameterError(f"{name} must be positive definite (smallest eigenvalue {eig.min():g})")
    if not definite and eig.min() < 0.0:
        raise ParameterError(
            f"{name} must be positive semi-definite (smallest eigenvalue {eig.min():g})"
        )
    return W

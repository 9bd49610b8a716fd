"""The matrix exponential in numpy alone (no scipy at run time, so FMUs need no scipy).

:func:`expm` is the scaling-and-squaring method with [13/13] Pade approximants of
Higham (2005), the method behind ``scipy.linalg.expm`` (which adds the refinements of
Al-Mohy and Higham, 2009). For the references' 8 x 8 systems it agrees with scipy to
about 1e-15 relative (``tests/test_references.py`` asserts 1e-12).

References
----------
N. J. Higham, "The scaling and squaring method for the matrix exponential revisited",
SIAM J. Matrix Anal. Appl. 26(4), 1179-1193, 2005 (Table 2.3, Algorithm 2.3).
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["expm"]

#: Coefficients b_0..b_13 of the [13/13] Pade approximant (Higham 2005, eq. (2.3)).
_B13 = (64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
        129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
        40840800.0, 960960.0, 16380.0, 182.0, 1.0)
#: theta_13: largest 1-norm for which [13/13] is accurate to double precision
#: (Higham 2005, Table 2.3); larger matrices are scaled by 2^-s first.
_THETA13 = 5.371920351148152e0


def _pade13(A: np.ndarray):
    """``(U, V)`` with ``r_13(A) = (V - U)^-1 (V + U)`` (Higham 2005, eq. (2.5))."""
    b = _B13
    I = np.eye(A.shape[0])
    A2 = A @ A
    A4 = A2 @ A2
    A6 = A4 @ A2
    U = A @ (A6 @ (b[13] * A6 + b[11] * A4 + b[9] * A2)
             + b[7] * A6 + b[5] * A4 + b[3] * A2 + b[1] * I)
    V = A6 @ (b[12] * A6 + b[10] * A4 + b[8] * A2) + b[6] * A6 + b[4] * A4 + b[2] * A2 \
        + b[0] * I
    return U, V


def expm(A: np.ndarray) -> np.ndarray:
    """``exp(A)`` of a square real matrix (Higham 2005, Algorithm 2.3 with m = 13)."""
    A = np.asarray(A, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"expm needs a square matrix, got shape {A.shape}")
    norm = np.linalg.norm(A, 1)
    if not math.isfinite(norm):
        raise ValueError("expm: the matrix has non-finite entries")
    # Always degree 13 (Higham's lower degrees for small norms only save products):
    # the result is then homogeneous in a coupling block, e.g. the references' state
    # is exactly linear in the set-point amplitude whatever the amplitude does to the
    # norm (tests/cosim/test_ssp.py compares two amplitudes to 1e-12).
    s = max(0, math.ceil(math.log2(norm / _THETA13))) if norm > 0 else 0
    U, V = _pade13(A / 2.0 ** s)
    X = np.linalg.solve(V - U, V + U)
    for _ in range(s):
        X = X @ X
    return X

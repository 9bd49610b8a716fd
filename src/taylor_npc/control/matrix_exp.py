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

#: Pade coefficients b_0..b_m of the [m/m] approximant (Higham 2005, eq. (2.3)).
_PADE = {
    3: (120.0, 60.0, 12.0, 1.0),
    5: (30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0),
    7: (17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0),
    9: (17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0, 2162160.0,
        110880.0, 3960.0, 90.0, 1.0),
    13: (64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
         1187353796428800.0, 129060195264000.0, 10559470521600.0, 670442572800.0,
         33522128640.0, 1323241920.0, 40840800.0, 960960.0, 16380.0, 182.0, 1.0),
}
#: theta_m: largest 1-norm for which the [m/m] approximant is accurate to double
#: precision (Higham 2005, Table 2.3).
_THETA = ((3, 1.495585217958292e-2), (5, 2.539398330063230e-1), (7, 9.504178996162932e-1),
          (9, 2.097847961257068e0))
_THETA13 = 5.371920351148152e0


def _pade(A: np.ndarray, m: int):
    b = _PADE[m]
    n = A.shape[0]
    I = np.eye(n)
    A2 = A @ A
    if m == 13:
        A4 = A2 @ A2
        A6 = A4 @ A2
        U = A @ (A6 @ (b[13] * A6 + b[11] * A4 + b[9] * A2)
                 + b[7] * A6 + b[5] * A4 + b[3] * A2 + b[1] * I)
        V = A6 @ (b[12] * A6 + b[10] * A4 + b[8] * A2) + b[6] * A6 + b[4] * A4 \
            + b[2] * A2 + b[0] * I
        return U, V
    powers = [I, A2]
    while len(powers) < (m + 1) // 2:
        powers.append(powers[-1] @ A2)
    U = A @ sum(b[2 * k + 1] * powers[k] for k in range(len(powers)))
    V = sum(b[2 * k] * powers[k] for k in range(len(powers)))
    return U, V


def expm(A: np.ndarray) -> np.ndarray:
    """``exp(A)`` of a square real matrix (Higham 2005, Algorithm 2.3)."""
    A = np.asarray(A, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"expm needs a square matrix, got shape {A.shape}")
    norm = np.linalg.norm(A, 1)
    if not math.isfinite(norm):
        raise ValueError("expm: the matrix has non-finite entries")
    for m, theta in _THETA:
        if norm <= theta:
            U, V = _pade(A, m)
            return np.linalg.solve(V - U, V + U)
    s = max(0, math.ceil(math.log2(norm / _THETA13))) if norm > 0 else 0
    U, V = _pade(A / 2.0 ** s, 13)
    X = np.linalg.solve(V - U, V + U)
    for _ in range(s):
        X = X @ X
    return X

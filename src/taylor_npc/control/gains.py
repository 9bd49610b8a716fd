"""Gains of the predictive laws, derived from the cost definitions by exact integration.

Every coefficient of laws (7), (11) and (23) is an integral over the horizon
[0, h] of products of Taylor-prediction polynomials and weight polynomials.
This module represents those polynomials exactly (rational coefficients,
:class:`fractions.Fraction`), integrates them exactly and only then evaluates
them at a numeric ``h``.  No coefficient is typed in by hand.

The recipe (Section 2 of the paper) is the same for every law: the predicted
error of block ``b`` over the horizon is

    e_b(t + T) = sum_k phi_bk(T) xi_k + psi_b(T) v,

where ``xi_k`` are quantities known at time t (errors, drift terms) and ``v``
is the quantity the input acts on.  The cost
``1/2 int_0^h sum_b e_b^T w_b(T) Q_b e_b dT + 1/2 u^T R u`` is quadratic in ``v``;
setting its gradient to zero gives

    (sum_b c_b Q_b + R_v) v = - sum_k (sum_b a_bk Q_b) xi_k,

with ``c_b = int psi_b^2 w_b`` and ``a_bk = int psi_b w_b phi_bk``.

References
----------
Hedjar, Toumi, Boucher, Dumur (2005), Int. J. Appl. Math. Comput. Sci. 15(4).
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from math import factorial
from typing import Mapping, Sequence

import numpy as np

__all__ = [
    "Monomial",
    "Poly",
    "integrate",
    "at_horizon",
    "block_coefficients",
    "arm_coefficients",
    "integral_coefficients",
    "PRINTED_INTEGRAL_Q0",
    "general_gains",
    "characteristic_polynomial",
    "ping_characteristic_polynomial",
]


@dataclass(frozen=True)
class Monomial:
    """An exact term ``coef * h**power``: the value of one horizon integral."""

    coef: Fraction
    power: int

    def __call__(self, h: float) -> float:
        return float(self.coef) * h**self.power

    def __mul__(self, other: Fraction | int) -> "Monomial":
        return Monomial(self.coef * Fraction(other), self.power)


class Poly:
    """A polynomial in T with exact rational coefficients, ``{degree: coef}``."""

    __slots__ = ("terms",)

    def __init__(self, terms: Mapping[int, Fraction | int] | None = None):
        self.terms = {k: Fraction(v) for k, v in (terms or {}).items() if v != 0}

    @classmethod
    def taylor(cls, k: int) -> "Poly":
        """The Taylor basis term ``T**k / k!``."""
        return cls({k: Fraction(1, factorial(k))})

    def __add__(self, other: "Poly") -> "Poly":
        out = dict(self.terms)
        for k, v in other.terms.items():
            out[k] = out.get(k, Fraction(0)) + v
        return Poly(out)

    def __mul__(self, other: "Poly") -> "Poly":
        out: dict[int, Fraction] = {}
        for i, a in self.terms.items():
            for j, b in other.terms.items():
                out[i + j] = out.get(i + j, Fraction(0)) + a * b
        return Poly(out)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Poly) and self.terms == other.terms

    def __repr__(self) -> str:
        return " + ".join(f"{c}*T^{k}" for k, c in sorted(self.terms.items())) or "0"


ONE = Poly({0: 1})
ZERO = Poly()


def integrate(p: Poly) -> Poly:
    """``int_0^h p(T) dT`` as a polynomial in h."""
    return Poly({k + 1: c / (k + 1) for k, c in p.terms.items()})


def _as_monomial(p: Poly) -> Monomial:
    """The horizon integrals here are single monomials in h; say so if not."""
    if not p.terms:
        return Monomial(Fraction(0), 0)
    if len(p.terms) != 1:
        raise ValueError(f"expected a monomial in h, got {p!r}")
    (power, coef), = p.terms.items()
    return Monomial(coef, power)


def at_horizon(p: Poly) -> Poly:
    """``p(h)``: the one-step (Ping, 1995) counterpart of :func:`integrate`."""
    return Poly(dict(p.terms))


def block_coefficients(
    phi: Mapping[str, Sequence[Poly]],
    psi: Mapping[str, Poly],
    weight: Mapping[str, Poly],
    known: Sequence[str],
    ping: bool = False,
) -> tuple[dict[str, dict[str, Monomial]], dict[str, Monomial]]:
    """Coefficients of the stationarity condition of a block-weighted cost.

    Parameters
    ----------
    phi : mapping block -> sequence of Poly
        ``phi[b][k]`` multiplies the known quantity ``known[k]`` in the
        prediction of block ``b``.
    psi : mapping block -> Poly
        Multiplies the input-affected quantity ``v`` in block ``b``.
    weight : mapping block -> Poly
        Time weight ``w_b(T)`` of the block's weight matrix (``1`` or ``T**2``).
    known : sequence of str
        Names of the known quantities, in the order of ``phi[b]``.
    ping : bool
        Minimise the one-step error at ``T = h`` (Ping, 1995) instead of
        its integral over ``[0, h]``.

    Returns
    -------
    a : dict known -> dict block -> Monomial
        ``a[k][b] = int_0^h psi_b w_b phi_bk dT``.
    c : dict block -> Monomial
        ``c[b] = int_0^h psi_b^2 w_b dT``.
    """
    op = at_horizon if ping else integrate
    a = {k: {b: _as_monomial(op(psi[b] * weight[b] * phi[b][i])) for b in phi} for i, k in enumerate(known)}
    c = {b: _as_monomial(op(psi[b] * psi[b] * weight[b])) for b in phi}
    return a, c


def arm_coefficients(ping: bool = False) -> tuple[dict[str, dict[str, Monomial]], dict[str, Monomial]]:
    """Exact coefficients of law (11), from cost (10) and the prediction above it.

    Known quantities: ``e1``, ``e2`` and ``r = f(x) - x_ddot_ref``; ``v = g(x) u``.
    Blocks ``Q1`` (weight 1) and ``Q2`` (weight ``T**2``).

    Returns
    -------
    a, c
        As :func:`block_coefficients`.  Law (11) reads
        ``u = -M P^-1 (a_e1 e1 + a_e2 e2 + a_r r)`` with
        ``P = c_Q1 Q1 + c_Q2 Q2 + M R M``.
    """
    T = Poly.taylor
    phi = {
        # e1(t+T) = e1 + T e1_dot + T^2/2 (f - x_ddot_ref) + T^2/2 g u
        "Q1": [T(0), T(1), T(2)],
        # e2(t+T) = e2 + T (f - x_dot_ref2) + T g u
        "Q2": [ZERO, T(0), T(1)],
    }
    psi = {"Q1": T(2), "Q2": T(1)}
    weight = {"Q1": ONE, "Q2": Poly({2: 1})}  # Eq. (10): diag(Q1, T^2 Q2)
    return block_coefficients(phi, psi, weight, ["e1", "e2", "r"], ping)


def integral_coefficients(ping: bool = False) -> tuple[dict[str, dict[str, Monomial]], dict[str, Monomial]]:
    """Exact coefficients ``alpha_0..alpha_3`` of law (23), from cost (22).

    Known quantities ``e0, e1, e2, r``; blocks ``Q0`` (weight 1, prediction
    (21)), ``Q1`` (weight 1) and ``Q2`` (weight ``T**2``).

    Returns
    -------
    alpha : dict 'alpha_0'..'alpha_3' -> dict block -> Monomial
        ``alpha_k = sum_b alpha[k][b] Q_b``; ``alpha_3`` is also the ``Q``
        part of ``P_bar`` in (23), since ``c_b = a_rb`` for every block.
    """
    T = Poly.taylor
    phi = {
        # Eq. (21): e0(t+T) = e0 + T e1 + T^2/2 e2 + T^3/6 (f - x_dot_ref2) + T^3/6 g u
        "Q0": [T(0), T(1), T(2), T(3)],
        "Q1": [ZERO, T(0), T(1), T(2)],
        "Q2": [ZERO, ZERO, T(0), T(1)],
    }
    psi = {"Q0": T(3), "Q1": T(2), "Q2": T(1)}
    weight = {"Q0": ONE, "Q1": ONE, "Q2": Poly({2: 1})}  # Eq. (22)
    a, c = block_coefficients(phi, psi, weight, ["e0", "e1", "e2", "r"], ping)
    assert a["r"] == c, "P_bar must equal alpha_3 + M R M"
    names = {"e0": "alpha_0", "e1": "alpha_1", "e2": "alpha_2", "r": "alpha_3"}
    return {names[k]: v for k, v in a.items()}, c


#: The Q0 parts of alpha_0..alpha_3 as printed in eq. (23) (erratum 1 in the
#: paper notes: the first three are twice the exact values, the last four times).
PRINTED_INTEGRAL_Q0 = {
    "alpha_0": Monomial(Fraction(1, 12), 4),
    "alpha_1": Monomial(Fraction(1, 15), 5),
    "alpha_2": Monomial(Fraction(1, 36), 6),
    "alpha_3": Monomial(Fraction(1, 63), 7),
}


def general_gains(
    h: float, Q: np.ndarray, r: Sequence[int]
) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """K(h), Gamma(h) and the V matrices of law (7) for relative degrees ``r``.

    With ``Lambda(T) = diag(T**r_i / r_i!)`` (eq. (4)):
    ``K = int Lambda Q``, ``Gamma = int Lambda Q Lambda`` and
    ``V = sum_k V_k c_k`` where ``c_k`` is the vector of
    ``L_f^(k-1) f_i - x_ref_i^(k)`` (zero where ``k > r_i``) and
    ``V_k = int Lambda Q D_k`` with ``D_k = diag(T**k / k! [k <= r_i])``.

    Parameters
    ----------
    h : float
        Prediction horizon, > 0.
    Q : (n, n) array
        State weight of cost (6).
    r : sequence of int
        Relative degree of every state, >= 1.

    Returns
    -------
    K, Gamma : (n, n) arrays
    V : list of (n, n) arrays, ``V[k-1]`` for k = 1..max(r)
    """
    n = len(r)
    Q = np.asarray(Q, dtype=float)
    lam = [Poly.taylor(ri) for ri in r]
    K = np.empty((n, n))
    Gamma = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            K[i, j] = _as_monomial(integrate(lam[i]))(h) * Q[i, j]
            Gamma[i, j] = _as_monomial(integrate(lam[i] * lam[j]))(h) * Q[i, j]
    V = []
    for k in range(1, max(r) + 1):
        Vk = np.zeros((n, n))
        for i in range(n):
            for j in range(n):
                if k <= r[j]:
                    Vk[i, j] = _as_monomial(integrate(lam[i] * Poly.taylor(k)))(h) * Q[i, j]
        V.append(Vk)
    return K, Gamma, V


def characteristic_polynomial(r: int, h: float = 1.0) -> np.ndarray:
    """Coefficients (highest power first) of the error dynamics (8).

    For one state of relative degree ``r`` with ``R = 0`` the law makes the
    prediction's weighted residual vanish: ``int_0^h T^r/r! e(t+T) dT = 0``,
    which is ``sum_j h^j / (j! (r+j+1)) e^(j) = 0``, eq. (8).  The
    coefficients are computed from that integral, not typed in.
    """
    lam = Poly.taylor(r)
    scale = _as_monomial(integrate(lam))  # h^(r+1)/(r+1)!, (8) is normalised by r!/h^(r+1)
    coeffs = [
        _as_monomial(integrate(lam * Poly.taylor(j))).coef / scale.coef / (r + 1) * h**j
        for j in range(r + 1)
    ]
    return np.array([float(c) for c in coeffs[::-1]])


def ping_characteristic_polynomial(r: int, h: float = 1.0) -> np.ndarray:
    """Error dynamics of Ping's (1995) one-step law: ``e(t+h) = 0`` predicted.

    ``sum_j h^j / j! e^(j) = 0``, highest power first.
    """
    return np.array([h**j / factorial(j) for j in range(r + 1)][::-1])

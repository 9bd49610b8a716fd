"""The gains module against the paper's printed closed forms and against quadrature."""

from fractions import Fraction as F
from math import factorial

import numpy as np
import pytest
from scipy.integrate import quad

from taylor_npc.control.gains import PRINTED_INTEGRAL_Q0, Monomial, arm_coefficients, characteristic_polynomial, general_gains, integral_coefficients, ping_characteristic_polynomial


def test_law_11_coefficients_are_the_printed_ones():
    a, c = arm_coefficients()
    # Eq. (11): h^3/6 Q1 e1 + h^4/8 (Q1 + 2 Q2) e2 + h^5/20 (Q1 + 4 Q2) (f - x_ref2_dot)
    assert a["e1"]["Q1"] == Monomial(F(1, 6), 3) and a["e1"]["Q2"].coef == 0
    assert a["e2"]["Q1"] == Monomial(F(1, 8), 4) and a["e2"]["Q2"] == Monomial(F(2, 8), 4)
    assert a["r"]["Q1"] == Monomial(F(1, 20), 5) and a["r"]["Q2"] == Monomial(F(4, 20), 5)
    # P = h^5/20 (Q1 + 4 Q2) + M R M
    assert c == {"Q1": Monomial(F(1, 20), 5), "Q2": Monomial(F(4, 20), 5)}


def test_law_23_q1_q2_parts_as_printed_and_q0_parts_exact():
    alpha, c = integral_coefficients()
    printed_q1_q2 = {
        "alpha_0": (None, None),
        "alpha_1": (Monomial(F(1, 6), 3), None),
        "alpha_2": (Monomial(F(1, 8), 4), Monomial(F(1, 4), 4)),
        "alpha_3": (Monomial(F(1, 20), 5), Monomial(F(1, 5), 5)),
    }
    for name, (q1, q2) in printed_q1_q2.items():
        assert alpha[name]["Q1"] == (q1 or Monomial(F(0), 0))
        assert alpha[name]["Q2"] == (q2 or Monomial(F(0), 0))
    # Erratum 1: exact Q0 parts
    exact_q0 = {
        "alpha_0": Monomial(F(1, 24), 4),
        "alpha_1": Monomial(F(1, 30), 5),
        "alpha_2": Monomial(F(1, 72), 6),
        "alpha_3": Monomial(F(1, 252), 7),
    }
    for name, m in exact_q0.items():
        assert alpha[name]["Q0"] == m
    # The printed ones are twice the exact ones for alpha_0..2 and four times for alpha_3
    ratios = {k: PRINTED_INTEGRAL_Q0[k].coef / exact_q0[k].coef for k in exact_q0}
    assert ratios == {"alpha_0": 2, "alpha_1": 2, "alpha_2": 2, "alpha_3": 4}
    # P_bar = alpha_3 + M R M
    assert c == alpha["alpha_3"]


def test_integral_gains_reduce_to_law_11_without_q0():
    a, _ = arm_coefficients()
    alpha, _ = integral_coefficients()
    for k, name in (("e1", "alpha_1"), ("e2", "alpha_2"), ("r", "alpha_3")):
        assert alpha[name]["Q1"] == a[k]["Q1"]
        assert alpha[name]["Q2"].coef == a[k]["Q2"].coef


def test_integral_coefficients_match_numerical_quadrature():
    """Minimise cost (22) numerically for a scalar joint and compare with alpha_k."""
    h, q0, q1, q2 = 0.37, 1.3, 0.7, 2.1
    alpha, _ = integral_coefficients()
    phi = {  # prediction (21) and the one above (11), as functions of T
        "Q0": (lambda T: [1, T, T**2 / 2, T**3 / 6], lambda T: T**3 / 6, lambda T: q0),
        "Q1": (lambda T: [0, 1, T, T**2 / 2], lambda T: T**2 / 2, lambda T: q1),
        "Q2": (lambda T: [0, 0, 1, T], lambda T: T, lambda T: q2 * T**2),
    }
    for i, name in enumerate(["alpha_0", "alpha_1", "alpha_2", "alpha_3"]):
        num = sum(quad(lambda T: ps(T) * w(T) * ph(T)[i], 0, h)[0] for ph, ps, w in phi.values())
        exact = alpha[name]["Q0"](h) * q0 + alpha[name]["Q1"](h) * q1 + alpha[name]["Q2"](h) * q2
        assert num == pytest.approx(exact, rel=1e-12)


def test_general_gains_match_quadrature(rng):
    r = [1, 2, 3]
    h = 0.3
    A = rng.normal(size=(3, 3))
    Q = A @ A.T + 3 * np.eye(3)
    K, Gamma, V = general_gains(h, Q, r)
    lam = lambda T, i: T ** r[i] / factorial(r[i])  # noqa: E731
    for i in range(3):
        for j in range(3):
            assert K[i, j] == pytest.approx(quad(lambda T: lam(T, i) * Q[i, j], 0, h)[0], rel=1e-12)
            assert Gamma[i, j] == pytest.approx(
                quad(lambda T: lam(T, i) * Q[i, j] * lam(T, j), 0, h)[0], rel=1e-12
            )
            for k in range(1, 4):
                expected = quad(lambda T: lam(T, i) * Q[i, j] * T**k / factorial(k), 0, h)[0] if k <= r[j] else 0
                assert V[k - 1][i, j] == pytest.approx(expected, rel=1e-12, abs=0)


@pytest.mark.parametrize("r", [1, 2, 3, 4, 5, 6])
def test_error_dynamics_8_coefficients(r):
    h = 0.01
    expected = [h**j / (factorial(j) * (r + j + 1)) for j in range(r + 1)][::-1]
    np.testing.assert_allclose(characteristic_polynomial(r, h), expected, rtol=1e-14)


def test_claimed_eigenvalues():
    h = 0.01
    s1 = np.roots(characteristic_polynomial(1, h))
    np.testing.assert_allclose(s1, [-3 / (2 * h)], rtol=1e-12)
    s2 = np.sort_complex(np.roots(characteristic_polynomial(2, h)))
    claimed = -5 / (4 * h) * (1 + np.array([-1j, 1j]) * np.sqrt(17 / 15))
    np.testing.assert_allclose(s2, np.sort_complex(claimed), rtol=1e-12)
    np.testing.assert_allclose(np.roots(ping_characteristic_polynomial(1, h)), [-1 / h], rtol=1e-12)
    p2 = np.sort_complex(np.roots(ping_characteristic_polynomial(2, h)))
    np.testing.assert_allclose(p2, np.sort_complex(-(1 + np.array([-1j, 1j])) / h), rtol=1e-12)
    # "higher tracking error dynamics compared with Ping's method"
    assert abs(s1[0]) > 1 / h and min(abs(s2.real)) > 1 / h


@pytest.mark.parametrize("r,hurwitz", [(1, True), (2, True), (3, True), (4, True), (5, False), (6, False)])
def test_error_dynamics_8_hurwitz_only_up_to_r4(r, hurwitz):
    roots = np.roots(characteristic_polynomial(r, 1.0))
    assert (roots.real.max() < 0) == hurwitz

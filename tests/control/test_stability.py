"""Error dynamics (12)-(14), Lemma 2 for (25), and decay rates fitted from simulations."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from conftest import report
from taylor_npc.control.arm_model import ArmParameters, inertia
from taylor_npc.control.law_arm import arm_alphas
from taylor_npc.control.law_general import GeneralLaw
from taylor_npc.control.scenarios import ArmScenario
from taylor_npc.control.references import ArmReference
from taylor_npc.control.simulate import simulate


def arm_error_matrix(h, q1, q2, P):
    """Lambda(x, h) of eq. (13)."""
    Pi = np.linalg.inv(P)
    n = P.shape[0]
    return np.block(
        [[np.zeros((n, n)), np.eye(n)], [-h**3 * q1 / 6 * Pi, -h**4 * (q1 + 2 * q2) / 8 * Pi]]
    )


@pytest.mark.parametrize("R", [0.0, 1e-12, 1e-8])
@pytest.mark.parametrize("q", [(0.0, 0.0), (0.0, 1.5), (1.0, -2.0)])
def test_arm_error_dynamics_eigenvalues_are_roots_of_14(R, q):
    h, q1, q2 = 0.01, 2e2, 2e2
    M = inertia(np.array(q), ArmParameters())
    P = h**5 / 20 * (q1 + 4 * q2) * np.eye(2) + R * M @ M  # P of (11)
    eig = np.sort_complex(np.linalg.eigvals(arm_error_matrix(h, q1, q2, P)))
    roots = []
    for lam_bar in np.linalg.eigvalsh(np.linalg.inv(P)):
        roots += list(np.roots([1.0, h**4 * (q1 + 2 * q2) / 8 * lam_bar, h**3 * q1 / 6 * lam_bar]))  # (14)
    np.testing.assert_allclose(eig, np.sort_complex(np.array(roots)), rtol=1e-9)
    assert eig.real.max() < 0  # Lemma 1
    if R == 0.0:
        # Erratum 8: with R -> 0 and the printed Q1, Q2 the error poles are -75 +- 32.3j
        np.testing.assert_allclose(eig.real, -75.0, rtol=1e-9)
        np.testing.assert_allclose(abs(eig.imag), np.sqrt(6666.67 - 75.0**2), rtol=1e-4)


def gamma_matrix(alphas, P_bar, mu):
    """Gamma(x, h) of eq. (24)."""
    Pi = np.linalg.inv(P_bar)
    n = P_bar.shape[0]
    Z, I = np.zeros((n, n)), np.eye(n)
    row = [-(1 + mu) * Pi @ alphas[k] for k in ("alpha_0", "alpha_1", "alpha_2")]
    return np.block([[Z, I, Z], [Z, Z, I], row])


@pytest.mark.parametrize("mu", [0.0, 0.3, -0.3])
def test_lemma_2_condition_decides_hurwitz(mu):
    """Sweep lambda_max(P_bar) across the bound of Lemma 2; Hurwitz exactly below it."""
    h = 0.05
    Q = np.eye(2)
    al = arm_alphas(h, 2e2 * Q, 2e2 * Q, 1e4 * Q)
    a0, a1, a2 = (al[k][0, 0] for k in ("alpha_0", "alpha_1", "alpha_2"))
    bound = (1 + mu) * a1 * a2 / a0  # Lemma 2
    for factor in (0.2, 0.9, 0.999, 1.001, 1.1, 5.0):
        P_bar = np.diag([0.5 * bound, factor * bound])
        eig = np.linalg.eigvals(gamma_matrix(al, P_bar, mu))
        assert (eig.real.max() < 0) == (factor < 1), factor
        # and the eigenvalues are the roots of (25) for each eigenvalue of P_bar^-1
        roots = []
        for lb in (1 / (0.5 * bound), 1 / (factor * bound)):
            roots += list(np.roots([1, (1 + mu) * a2 * lb, (1 + mu) * a1 * lb, (1 + mu) * a0 * lb]))
        np.testing.assert_allclose(np.sort_complex(eig), np.sort_complex(np.array(roots)), rtol=1e-6)


def test_lemma_2_holds_for_the_paper_integral_settings():
    h = 0.01
    Q = np.eye(2)
    al = arm_alphas(h, 2e2 * Q, 2e2 * Q, 1e4 * Q)
    M = inertia(np.array([0.0, 0.0]), ArmParameters())
    for R in (0.0, 1e-12, 1e-8):
        P_bar = al["alpha_3"] + R * M @ M
        lhs = np.linalg.eigvalsh(P_bar).max()
        rhs = al["alpha_1"][0, 0] * al["alpha_2"][0, 0] / al["alpha_0"][0, 0]
        report(f"Lemma 2 at R={R:g}: lambda_max(P_bar) / bound", lhs / rhs)
        assert lhs < rhs


def chain_decay(r, h, t_end):
    """Continuous closed loop x^(r) = u under law (7); returns (t, e)."""
    law = GeneralLaw(h, 1.0, 0.0, [r], m=1)

    def rhs(t, z):
        # the single state has relative degree r: c_k = z_k (k < r), c_r = L_f^{r-1} f - x_ref^(r) = 0
        c = [np.array([z[k]]) for k in range(1, r)] + [np.array([0.0])]
        u = law.control(np.array([z[0]]), np.array([[1.0]]), c)[0]
        return list(z[1:]) + [u]

    z0 = [1.0] + [0.0] * (r - 1)
    sol = solve_ivp(rhs, (0, t_end), z0, rtol=1e-11, atol=1e-14, dense_output=True, method="DOP853")
    t = np.linspace(0, t_end, 400)
    return t, sol.sol(t)[0]


def test_simulated_decay_rate_relative_degree_1():
    h = 0.02
    t, e = chain_decay(1, h, 5 * h)
    rate = np.polyfit(t, np.log(np.abs(e)), 1)[0]
    report("fitted decay, r=1 (analytic -3/(2h) = -75)", rate)
    assert rate == pytest.approx(-3 / (2 * h), rel=1e-6)


def test_simulated_decay_rate_relative_degree_2():
    h = 0.02
    t, e = chain_decay(2, h, 8 * h)
    sigma, omega = -5 / (4 * h), 5 / (4 * h) * np.sqrt(17 / 15)
    # The solution is A exp(sigma t) cos(omega t + phi): fit (sigma, omega) by least squares.
    from scipy.optimize import curve_fit

    model = lambda t, A, s, w, ph: A * np.exp(s * t) * np.cos(w * t + ph)  # noqa: E731
    (A, s, w, ph), _ = curve_fit(model, t, e, p0=[1.0, -50.0, 50.0, 0.0])
    report("fitted sigma, omega, r=2", (s, w, "analytic", sigma, omega))
    assert s == pytest.approx(sigma, rel=1e-5)
    assert w == pytest.approx(omega, rel=1e-5)


def test_sampled_arm_error_decays_at_the_predicted_rate():
    """The sampled arm loop (Ts = 0.1 ms, R = 0) decays as -75 +- 32j from eq. (14)."""
    sc = ArmScenario(
        R=(0.0, 0.0), observer=False, x0=(0.05, -0.05, 0.0, 0.0), Ts=1e-4, t_final=0.08,
        reference=ArmReference(amplitude=0.0),
    )
    res = simulate(sc)
    assert res.error is None
    e = res["q"][:, 0]
    from scipy.optimize import curve_fit

    model = lambda t, A, s, w, ph: A * np.exp(s * t) * np.cos(w * t + ph)  # noqa: E731
    (A, s, w, ph), _ = curve_fit(model, res.t, e, p0=[0.05, -70.0, 30.0, 0.0])
    report("sampled arm fitted (sigma, omega), analytic (-75, 32.27)", (s, w))
    assert s == pytest.approx(-75.0, rel=0.01)  # ZOH: Ts |lambda| = 0.008
    assert w == pytest.approx(np.sqrt(20000 / 3 - 75**2), rel=0.01)


def ping_chain_decay(r, h, t_end):
    law = GeneralLaw(h, 1.0, 0.0, [r], m=1, method="ping")

    def rhs(t, z):
        c = [np.array([z[k]]) for k in range(1, r)] + [np.array([0.0])]
        return list(z[1:]) + [law.control(np.array([z[0]]), np.array([[1.0]]), c)[0]]

    sol = solve_ivp(rhs, (0, t_end), [1.0] + [0.0] * (r - 1), rtol=1e-11, atol=1e-14, dense_output=True)
    t = np.linspace(0, t_end, 400)
    return t, sol.sol(t)[0]


def test_simulated_decay_of_pings_law():
    h = 0.02
    t, e = ping_chain_decay(1, h, 5 * h)
    rate = np.polyfit(t, np.log(np.abs(e)), 1)[0]
    report("Ping r=1 fitted decay (analytic -1/h = -50)", rate)
    assert rate == pytest.approx(-1 / h, rel=1e-6)
    assert abs(rate) < 3 / (2 * h)  # slower than the horizon law: the paper's claim


def test_ping_arm_law_gives_minus_one_plus_minus_j_over_h():
    """Ping's method on the arm (Q2 -> 0, R = 0): e1'' + (2/h) e1' + (2/h^2) e1 = 0."""
    h = 0.01
    al = arm_alphas(h, np.eye(2), 1e-12 * np.eye(2), method="ping")
    kp = al["alpha_1"][0, 0] / al["alpha_3"][0, 0]
    kd = al["alpha_2"][0, 0] / al["alpha_3"][0, 0]
    roots = np.sort_complex(np.roots([1.0, kd, kp]))
    np.testing.assert_allclose(roots, np.sort_complex(-(1 + np.array([-1j, 1j])) / h), rtol=1e-6)

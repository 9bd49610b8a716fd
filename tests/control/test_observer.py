"""Gauthier's observer: eq. (34) against its closed form, gain, sign and decay rate."""

import numpy as np
import pytest

from conftest import report
from taylor_npc.control.arm_model import ArmModel, ArmParameters, gravity
from taylor_npc.control.errors import ParameterError
from taylor_npc.control.observer import A_i, C_i, GauthierObserver, observer_gain, riccati_S
from taylor_npc.control.plant import PlantIntegrator


@pytest.mark.parametrize("theta", [0.5, 10.0, 50.0, 400.0])
def test_riccati_solution_matches_closed_form(theta):
    S = riccati_S(theta)
    closed = np.array([[1 / theta, -1 / theta**2], [-1 / theta**2, 2 / theta**3]])  # erratum 3
    np.testing.assert_allclose(S, closed, rtol=1e-9)
    np.testing.assert_allclose(theta * S + A_i.T @ S + S @ A_i, C_i.T @ C_i, atol=1e-12)  # (34)
    np.testing.assert_allclose(observer_gain(theta), [2 * theta, theta**2], rtol=1e-9)


@pytest.mark.parametrize("theta", [10.0, 50.0])
def test_linear_error_dynamics_have_a_double_pole_at_minus_theta(theta):
    """With the + sign of erratum 3, A - S^-1 C^T C has eigenvalues -theta, -theta."""
    L = observer_gain(theta)[:, None]
    eig = np.linalg.eigvals(A_i - L @ C_i)
    np.testing.assert_allclose(eig, [-theta, -theta], rtol=1e-6)
    eig_printed = np.linalg.eigvals(A_i + L @ C_i)  # the sign as printed in (33)
    assert eig_printed.real.max() > 0


def test_observer_estimation_error_decays_at_theta():
    """Arm held at rest by gravity compensation, x_hat(0) = 0: the error decays as t e^{-theta t}."""
    theta, Ts = 40.0, 1e-3
    p = ArmParameters()
    q0 = np.array([0.1, 0.1])
    tau = gravity(q0, p).tolist()
    plant = PlantIntegrator(ArmModel(p).rhs, [*q0, 0.0, 0.0], 1e-10, 1e-12)
    obs = GauthierObserver(p, theta)
    x_hat, y_prev, errs = list(obs.x_hat0), plant.x[:2], []
    for _ in range(400):
        plant.advance(tau, Ts)
        y = plant.x[:2]
        x_hat = obs.advance(x_hat, y_prev, y, tau, Ts)
        y_prev = y
        errs.append(np.abs(np.subtract(x_hat, plant.x)).max())
    t = Ts * np.arange(1, 401)
    m = (t > 0.1) & (t < 0.35)
    # log(err) = log(a + b t) - theta t; remove the polynomial factor with a fit on log(err / t)
    rate = np.polyfit(t[m], np.log(np.array(errs)[m] / t[m]), 1)[0]
    report("observer fitted decay rate (theta = 40)", rate)
    assert rate == pytest.approx(-theta, rel=0.05)
    assert errs[-1] < 1e-5


@pytest.mark.parametrize("theta", [0.0, -1.0, float("nan")])
def test_bad_theta_is_rejected_by_name(theta):
    with pytest.raises(ParameterError, match="^theta"):
        GauthierObserver(ArmParameters(), theta)


def test_closed_form_S_solves_eq_34_as_scipy_does():
    """riccati_S is the closed form of erratum 3; scipy's Lyapunov solver agrees."""
    import numpy as np
    from scipy.linalg import solve_continuous_lyapunov

    from taylor_npc.control.observer import A_i, C_i, riccati_S
    for theta in (0.1, 1.0, 7.5, 50.0, 1e3):
        a = (A_i + 0.5 * theta * np.eye(2)).T
        expected = solve_continuous_lyapunov(a, C_i.T @ C_i)
        S = riccati_S(theta)
        assert np.abs(S - expected).max() <= 1e-12 * np.abs(expected).max()
        # eq. (34) itself: theta S + A^T S + S A = C^T C
        residual = theta * S + A_i.T @ S + S @ A_i - C_i.T @ C_i
        assert np.abs(residual).max() <= 1e-12 * np.abs(S).max()

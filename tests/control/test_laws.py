"""The implemented laws against the printed closed forms, for random h, Q, R and states."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from taylor_npc.control.arm_model import ArmParameters, coriolis, gravity, inertia
from taylor_npc.control.errors import NonFiniteError, ParameterError
from taylor_npc.control.law_arm import ArmLaw
from taylor_npc.control.law_general import GeneralLaw
from taylor_npc.control.law_unicycle import UnicycleLaw, printed_law_30

pos = st.floats(min_value=1e-3, max_value=1e3)
angle = st.floats(min_value=-math.pi, max_value=math.pi)
small = st.floats(min_value=-5.0, max_value=5.0)


def spd(diag, off):
    """A symmetric positive-definite 2x2 weight from two diagonals and a correlation."""
    d = np.sqrt(np.asarray(diag))
    C = np.array([[1.0, off], [off, 1.0]])
    W = d[:, None] * C * d[None, :]
    return 0.5 * (W + W.T)


def printed_law_11(p, h, Q1, Q2, R, x, qr, qdr, qddr):
    """Eq. (11) transcribed with numpy, from M, C, G of Section 3.2."""
    q, qd = np.asarray(x[:2]), np.asarray(x[2:])
    M = inertia(q, p)
    f = -np.linalg.solve(M, coriolis(q, qd, p) @ qd + gravity(q, p))
    P = h**5 / 20 * (Q1 + 4 * Q2) + M @ R @ M
    w = h**3 / 6 * Q1 @ (q - qr) + h**4 / 8 * (Q1 + 2 * Q2) @ (qd - qdr) + h**5 / 20 * (Q1 + 4 * Q2) @ (f - qddr)
    return -M @ np.linalg.solve(P, w)


def exact_law_23(p, h, Q0, Q1, Q2, R, x, qr, qdr, qddr, e0):
    """Eq. (23) with the exact Q0 coefficients of erratum 1."""
    q, qd = np.asarray(x[:2]), np.asarray(x[2:])
    M = inertia(q, p)
    f = -np.linalg.solve(M, coriolis(q, qd, p) @ qd + gravity(q, p))
    a0 = h**4 / 24 * Q0
    a1 = h**5 / 30 * Q0 + h**3 / 6 * Q1
    a2 = h**6 / 72 * Q0 + h**4 / 8 * Q1 + h**4 / 4 * Q2
    a3 = h**7 / 252 * Q0 + h**5 / 20 * Q1 + h**5 / 5 * Q2
    w = a0 @ e0 + a1 @ (q - qr) + a2 @ (qd - qdr) + a3 @ (f - qddr)
    return -M @ np.linalg.solve(a3 + M @ R @ M, w)


@settings(max_examples=200, deadline=None)
@given(
    h=st.floats(min_value=1e-3, max_value=0.5),
    q1=st.tuples(pos, pos), q2=st.tuples(pos, pos), r=st.tuples(pos, pos),
    c=st.floats(min_value=-0.9, max_value=0.9),
    x=st.tuples(angle, angle, small, small), qr=st.tuples(angle, angle),
    qdr=st.tuples(small, small), qddr=st.tuples(small, small),
)
def test_arm_law_equals_printed_11(h, q1, q2, r, c, x, qr, qdr, qddr):
    p = ArmParameters()
    Q1, Q2, R = spd(q1, c), spd(q2, -c), spd(r, 0.5 * c) * 1e-9
    law = ArmLaw(p, h, Q1, Q2, R)
    expected = printed_law_11(p, h, Q1, Q2, R, x, np.array(qr), np.array(qdr), np.array(qddr))
    np.testing.assert_allclose(law.torque(x, qr, qdr, qddr, None), expected, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(law.torque_numpy(x, qr, qdr, qddr), expected, rtol=1e-8, atol=1e-8)


@settings(max_examples=200, deadline=None)
@given(
    h=st.floats(min_value=1e-3, max_value=0.5),
    q0=st.tuples(pos, pos), q1=st.tuples(pos, pos), q2=st.tuples(pos, pos),
    x=st.tuples(angle, angle, small, small), qr=st.tuples(angle, angle),
    qdr=st.tuples(small, small), qddr=st.tuples(small, small), e0=st.tuples(small, small),
)
def test_integral_law_equals_exact_23(h, q0, q1, q2, x, qr, qdr, qddr, e0):
    p = ArmParameters()
    Q0, Q1, Q2, R = np.diag(q0), np.diag(q1), np.diag(q2), 1e-10 * np.eye(2)
    law = ArmLaw(p, h, Q1, Q2, R, Q0=Q0)
    expected = exact_law_23(p, h, Q0, Q1, Q2, R, x, np.array(qr), np.array(qdr), np.array(qddr), np.array(e0))
    np.testing.assert_allclose(law.torque(x, qr, qdr, qddr, e0), expected, rtol=1e-8, atol=1e-8)


def test_printed_integral_coefficients_are_selectable():
    p, h = ArmParameters(), 0.2
    Q = 1e2 * np.eye(2)
    exact = ArmLaw(p, h, Q, Q, 0, Q0=1e4, coefficients="exact").alphas
    printed = ArmLaw(p, h, Q, Q, 0, Q0=1e4, coefficients="printed").alphas
    np.testing.assert_allclose(printed["alpha_0"], 2 * exact["alpha_0"])
    np.testing.assert_allclose(printed["alpha_3"] - exact["alpha_3"], 3 * h**7 / 252 * 1e4 * np.eye(2))


@settings(max_examples=200, deadline=None)
@given(
    h=st.floats(min_value=1e-3, max_value=0.5),
    q=st.tuples(pos, pos, pos), r=st.tuples(pos, pos),
    d=st.floats(min_value=0.0, max_value=2.0),
    Z=st.tuples(small, small, angle), Zr=st.tuples(small, small, angle),
    Zrd=st.tuples(small, small, small),
)
def test_unicycle_law_equals_printed_30(h, q, r, d, Z, Zr, Zrd):
    Q, R = np.diag(q), np.diag(r) * 1e-6
    law = UnicycleLaw(h, Q, R, d)
    expected = printed_law_30(h, Q, R, d, Z, Zr, Zrd)
    np.testing.assert_allclose(law.control(Z, Zr, Zrd), expected, rtol=1e-7, atol=1e-9)


def test_unicycle_law_is_law_7():
    """Law (30) is law (7) with r = (1, 1, 1), f = 0 and W = G."""
    h, Q, R, d = 0.05, np.diag([1e4, 2e4, 5e3]), np.diag([1e-3, 2e-3]), 0.5
    Z, Zr, Zrd = (0.3, 4.0, -2.0), (0.0, 0.0, 0.1), (15.0, 1.0, 4.0)
    general = GeneralLaw(h, Q, R, [1, 1, 1], m=2)
    theta = Z[2]
    W = np.array([[math.cos(theta), -d * math.sin(theta)], [math.sin(theta), d * math.cos(theta)], [0, 1]])
    u = general.control(np.subtract(Z, Zr), W, [-np.asarray(Zrd)])
    np.testing.assert_allclose(UnicycleLaw(h, Q, R, d).control(Z, Zr, Zrd), u, rtol=1e-10)


def test_r0_q2_0_is_computed_torque():
    """With R = 0 and Q2 -> 0, law (11) is computed torque, Kp = 10/(3h^2), Kd = 5/(2h)."""
    p, h = ArmParameters(), 0.01
    law = ArmLaw(p, h, 2e2, 1e-12, 0.0)
    x, qr, qdr, qddr = (0.2, -0.4, 0.5, -1.0), (0.3, 0.1), (0.2, 0.0), (1.0, -2.0)
    q, qd = np.array(x[:2]), np.array(x[2:])
    Kp, Kd = 10 / (3 * h**2), 5 / (2 * h)
    M = inertia(q, p)
    ct = M @ (np.array(qddr) - Kp * (q - qr) - Kd * (qd - qdr)) + coriolis(q, qd, p) @ qd + gravity(q, p)
    np.testing.assert_allclose(law.torque(x, qr, qdr, qddr, None), ct, rtol=1e-7)


def test_saturation_clips_each_torque():
    law = ArmLaw(ArmParameters(), 0.01, 2e2, 2e2, 1e-12, tau_max=(100.0, 50.0))
    tau = law.torque((1.0, 1.0, 0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), None)
    assert tau == [-100.0, -50.0]


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"h": 0.0}, "h"),
        ({"h": -0.01}, "h"),
        ({"Q1": -1.0}, "Q1"),
        ({"Q2": np.array([[1.0, 2.0], [2.0, 1.0]])}, "Q2"),
        ({"R": -1e-8}, "R"),
        ({"Q0": 0.0}, "Q0"),
        ({"tau_max": (10.0, -1.0)}, "tau_max"),
        ({"coefficients": "typo"}, "coefficients"),
    ],
)
def test_bad_arm_law_parameters_name_the_variable(kwargs, name):
    args = {"h": 0.01, "Q1": 2e2, "Q2": 2e2, "R": 1e-8}
    args.update(kwargs)
    with pytest.raises(ParameterError, match=rf"^{name}\b"):
        ArmLaw(ArmParameters(), **args)


def test_nan_state_is_reported_by_name():
    law = ArmLaw(ArmParameters(), 0.01, 2e2, 2e2, 1e-8)
    with pytest.raises(NonFiniteError, match="tau"):
        law.torque((float("nan"), 0.0, 0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), None)


def test_unicycle_non_square_w_needs_R():
    """With R = 0, G^T Q G is still 2x2 invertible, the law exists (erratum 7)."""
    law = UnicycleLaw(0.01, 1e4, 0.0)
    u = law.control((0.0, 1.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0))
    assert all(math.isfinite(v) for v in u)

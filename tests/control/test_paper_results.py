"""The paper's qualitative results (Section 3), each as a measured figure.

Thresholds are physical statements, not fitted to the output: "tight" is
below 0.1 degree, a steady-state error is one that stays above 1 degree
and changes by < 1 % over the last 10 s, "driven towards zero" is a ten-
fold reduction.  Run with ``pytest -s`` to see the figures.
"""

import math

import numpy as np
import pytest

from conftest import report
from taylor_npc import presets
from taylor_npc.control.simulate import simulate
from taylor_npc.control.unicycle_model import UnicycleParameters

DEG = math.pi / 180


# One xdist worker runs this module: its module-scoped fixture is built once.
pytestmark = pytest.mark.xdist_group("paper-results")


@pytest.fixture(scope="module")
def runs():
    names = [
        "arm-nominal-tight",
        "arm-nominal-printed",
        "arm-mismatch-tight",
        "arm-integral-tight",
        "arm-integral-tight-printed-alpha",
        "arm-mismatch-printed",
        "unicycle",
    ]
    out = {n: simulate(presets.get(n)) for n in names}
    for n, r in out.items():
        assert r.error is None, (n, r.error)
    return out


def at(res, t):
    return int(round(t / res.scenario.Ts))


def test_nominal_tracking_is_tight_with_the_tight_preset(runs):
    r = runs["arm-nominal-tight"]
    e = r["q"] - r["q_ref"]
    late = np.abs(e[r.t >= 0.5]).max()
    report("arm-nominal-tight max |q - q_ref| for t >= 0.5 s [rad]", late)
    report("arm-nominal-tight max |tau| [N m]", np.abs(r["tau"]).max(0))
    assert late < 0.1 * DEG


def test_printed_weights_track_poorly_as_erratum_6_predicts(runs):
    r = runs["arm-nominal-printed"]
    e = r["q"] - r["q_ref"]
    late = np.abs(e[r.t >= 0.5]).max(0)
    report("arm-nominal-printed max |q - q_ref| for t >= 0.5 s [rad], per joint", late)
    report("arm-nominal-printed |e(3 s)| [rad]", np.abs(e[-1]))
    # A weak PD-like loop: errors of tens of degrees under gravity, not tight tracking.
    assert late[0] > 10 * DEG


def test_mismatch_leaves_a_steady_state_error_in_q2(runs):
    r = runs["arm-mismatch-tight"]
    e2 = (r["q"] - r["q_ref"])[:, 1]
    e10, e20 = e2[at(r, 10.0)], e2[at(r, 20.0)]
    report("arm-mismatch-tight e2(10 s), e2(20 s) [rad]", (e10, e20))
    assert abs(e20) > 1 * DEG
    assert abs(e20 - e10) < 0.01 * abs(e20)


def test_integral_action_drives_the_q2_error_towards_zero(runs):
    base = runs["arm-mismatch-tight"]
    r = runs["arm-integral-tight"]
    e2 = np.abs((r["q"] - r["q_ref"])[:, 1])
    e2_base = abs((base["q"] - base["q_ref"])[at(base, 20.0), 1])
    ratio = e2[at(r, 20.0)] / e2_base
    # time constant of the decay over 5..20 s
    m = (r.t >= 5.0) & (r.t <= 20.0)
    tau_fit = -1.0 / np.polyfit(r.t[m], np.log(e2[m]), 1)[0]
    # slow root of (25) for the nominal model (mu = 0), R neglected
    al = r.scenario.law().alphas
    P = al["alpha_3"][0, 0]
    slow = min(abs(np.roots([1, al["alpha_2"][0, 0] / P, al["alpha_1"][0, 0] / P, al["alpha_0"][0, 0] / P])))
    report("arm-integral-tight |e2(20 s)| / no-integral |e2(20 s)|", ratio)
    report("fitted decay time constant of e2 [s], slow pole of (25) [s]", (tau_fit, 1 / slow))
    assert ratio < 0.1
    assert 0.5 / slow < tau_fit < 2.0 / slow


def test_printed_alpha_integrates_faster(runs):
    """The printed Q0 coefficients are twice the exact ones: a faster integral loop."""
    ex = runs["arm-integral-tight"]
    pr = runs["arm-integral-tight-printed-alpha"]
    e_ex = abs((ex["q"] - ex["q_ref"])[at(ex, 10.0), 1])
    e_pr = abs((pr["q"] - pr["q_ref"])[at(pr, 10.0), 1])
    report("|e2(10 s)| exact vs printed alpha", (e_ex, e_pr))
    assert e_pr < 0.5 * e_ex


def test_observer_error_decays_from_zero_initial_estimate(runs):
    r = runs["arm-nominal-tight"]
    err = np.abs(r["x_hat"] - np.c_[r["q"], r["q_dot"]])
    e_pos = err[:, :2].max(1)
    report("observer position error at 0, 0.1, 0.3, 1 s [rad]", e_pos[[0, at(r, 0.1), at(r, 0.3), at(r, 1.0)]])
    report("observer max error (all states) for t >= 0.5 s", err[r.t >= 0.5].max())
    assert e_pos[0] == pytest.approx(0.1)
    assert e_pos[at(r, 0.3)] < 1e-3 * e_pos[0]
    assert err[r.t >= 0.5].max() < 1e-4


def test_unicycle_converges_to_the_circle(runs):
    r = runs["unicycle"]
    ref = r.scenario.reference
    rad = ref.v_ref / ref.w_ref
    cx = ref.x0 - rad * math.sin(ref.theta0)
    cy = ref.y0 + rad * math.cos(ref.theta0)
    dist = np.abs(np.hypot(r["Z"][:, 0] - cx, r["Z"][:, 1] - cy) - rad)
    report("unicycle distance to the circle at 0, 0.5, 1, 3 s [m]", dist[[0, at(r, 0.5), at(r, 1.0), -1]])
    report("unicycle e_r at 0, 1, 3 s [m]", r["e_r"][[0, at(r, 1.0), -1]])
    report("unicycle max |v|, |w|", np.abs(r["U"]).max(0))
    # From 3.5 m off the circle to a constant residual of a few tens of cm (erratum 7).
    assert dist[-1] < 0.1 * dist[0]
    assert abs(dist[-1] - dist[at(r, 2.0)]) < 1e-3


def test_unicycle_residual_is_the_off_axis_heading():
    """Erratum 7: a residual that depends on d remains.

    The point of (28) at distance d ahead of the axle runs along the circle of
    radius rho = v_ref / w_ref only with the heading offset asin(d / rho) from
    the reference's (the axle then runs on a circle of radius sqrt(rho^2 - d^2)).
    Law (30) splits that offset between heading and position error as Q
    weighs them: with the position weighted far above the heading the
    position error vanishes and the heading error is exactly -asin(d / rho).
    """
    base = presets.get("unicycle")
    rho = base.reference.v_ref / base.reference.w_ref
    for d in (0.25, 0.5, 1.0):
        paper = simulate(base.with_(plant=UnicycleParameters(d=d), d_model=d, t_final=2.0))
        r = simulate(base.with_(plant=UnicycleParameters(d=d), d_model=d, t_final=2.0, Q=(1e6, 1e6, 1e2)))
        e_theta = r["Z"][-1, 2] - r["Z_ref"][-1, 2]
        report(
            f"unicycle d={d}: final e_r with paper Q [m]; with Q=(1e6,1e6,1e2): e_theta, -asin(d/rho), e_r",
            (paper["e_r"][-1], e_theta, -math.asin(d / rho), r["e_r"][-1]),
        )
        assert e_theta == pytest.approx(-math.asin(d / rho), rel=1e-3)
        assert r["e_r"][-1] < 1e-4

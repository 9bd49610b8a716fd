"""On-line NMPC (extra taylor-npc[peers]): model, transcription, solvers, constraints, loop."""

import math

import numpy as np
import pytest

from conftest import report

pytest.importorskip("casadi")
import casadi as ca  # noqa: E402

from taylor_npc import presets  # noqa: E402
from taylor_npc.control.arm_model import ArmModel, ArmParameters  # noqa: E402
from taylor_npc.control.errors import ParameterError  # noqa: E402
from taylor_npc.peers.scenarios import peer_of  # noqa: E402
from taylor_npc.peers.nmpc import ArmNmpc, NmpcController, arm_rhs_casadi  # noqa: E402
from taylor_npc.control.simulate import simulate  # noqa: E402

# one xdist worker runs this module: its module-scoped fixture is built once
pytestmark = pytest.mark.xdist_group("nmpc")

TIGHT = presets.get("arm-nominal-tight")


def solver(name, **kw):
    sc = TIGHT
    return ArmNmpc(sc.model, sc.h, sc.Q1, sc.Q2, sc.R, solver=name, **kw)


@pytest.fixture(scope="module")
def solvers():
    return {name: solver(name) for name in ("ipopt", "sqp", "rti")}


def test_casadi_model_is_the_core_model(rng):
    p = ArmParameters(m2=7.0, lc2=0.4)
    model = ArmModel(p)
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 2)
    f = ca.Function("f", [x, u], [arm_rhs_casadi(model, x, u)])
    for _ in range(20):
        xv, uv = rng.uniform(-3, 3, 4), rng.uniform(-100, 100, 2)
        np.testing.assert_allclose(f(xv, uv).full().ravel(), model.rhs(xv, uv), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("k", [0, 100, 400])
def test_one_move_nmpc_is_law_11_without_the_taylor_approximation(solvers, k):
    """Same cost (10), horizon and weights: the torques differ by the Taylor truncation.

    The second-order expansion neglects terms of third order in T <= h; here they move
    the torque by 0.03-0.3 % (measured). The bound 0.5 % is that margin, not a derived
    one; a wrong weight moves the torque by more than 10 % (next test but one).
    """
    ref = TIGHT.reference.sampler(TIGHT.Ts)
    law = TIGHT.law()
    x = [0.1, 0.1, 0.0, 0.0] if k == 0 else [v + 0.01 for v in ref.at(k)[0]] + [0.0, 0.0]
    qr, qdr, qddr = ref.at(k)
    tau_law = np.array(law.torque(x, qr, qdr, qddr, None))
    tau, _, ok = solvers["ipopt"].solve(x, qr, qdr, qddr)
    assert ok
    rel = np.abs(np.array(tau) - tau_law).max() / np.abs(tau_law).max()
    report(f"NMPC (IPOPT) vs law (11) at sample {k}, relative torque difference", rel)
    assert rel < 5e-3


def test_the_solvers_agree_at_convergence(solvers):
    ref = TIGHT.reference.sampler(TIGHT.Ts)
    qr, qdr, qddr = ref.at(200)
    x = [qr[0] + 0.02, qr[1] - 0.01, 0.1, -0.2]
    taus = {n: np.array(s.solve(x, qr, qdr, qddr)[0]) for n, s in solvers.items()}
    scale = np.abs(taus["ipopt"]).max()
    for n in ("sqp", "rti"):
        assert np.abs(taus[n] - taus["ipopt"]).max() < 1e-6 * scale, n


def test_a_wrong_weight_would_be_seen(solvers):
    """Guard for the tolerance above: dropping the T^2 of Q2 moves the torque > 10 %."""
    sc = TIGHT
    ref = sc.reference.sampler(sc.Ts)
    qr, qdr, qddr = ref.at(0)
    x = [0.1, 0.1, 0.0, 0.0]
    right = np.array(solvers["ipopt"].solve(x, qr, qdr, qddr)[0])
    # T^2 Q2 with T <= h = 0.01 is at most 1e-4 Q2: a plain Q2 weights velocities 1e4 x more
    wrong = ArmNmpc(sc.model, sc.h, sc.Q1, np.array(sc.Q2) * 1e4 / 3, sc.R, solver="ipopt")
    other = np.array(wrong.solve(x, qr, qdr, qddr)[0])
    assert np.abs(other - right).max() > 0.1 * np.abs(right).max()


def test_torque_limits_are_constraints():
    nm = solver("ipopt", tau_max=(500.0, 200.0))
    ref = TIGHT.reference.sampler(TIGHT.Ts)
    qr, qdr, qddr = ref.at(0)
    tau, warm, ok = nm.solve([0.1, 0.1, 0.0, 0.0], qr, qdr, qddr)
    assert ok
    assert abs(tau[0]) <= 500.0 + 1e-6 and abs(tau[1]) <= 200.0 + 1e-6
    # unconstrained: about (-1.2e4, -3.7e3); the constrained optimum is not the clipped one
    x = [0.1, 0.1, 0.0, 0.0]
    free = np.array(solver("ipopt").solve(x, qr, qdr, qddr)[0])
    clipped = np.clip(free, [-500, -200], [500, 200])
    report("NMPC with limits vs clipped unconstrained torque", (tau, clipped.tolist()))
    assert abs(tau[1]) == pytest.approx(200.0, rel=1e-6)  # active bound
    assert nm.cost(x, qr, qdr, qddr, tau) < nm.cost(x, qr, qdr, qddr, clipped)
    rti = solver("rti", tau_max=(500.0, 200.0))
    tau_rti = rti.solve([0.1, 0.1, 0.0, 0.0], qr, qdr, qddr)[0]
    np.testing.assert_allclose(tau_rti, tau, rtol=1e-5, atol=1e-5)


def test_closed_loop_nmpc_tracks_like_law_11():
    sc = TIGHT.with_(t_final=0.3)
    npc = simulate(sc)
    for name in ("nmpc_rti", "nmpc_ipopt"):
        r = simulate(peer_of(sc, name))
        assert r.error is None
        dq = np.abs(r["q"] - npc["q"]).max()
        report(f"{name} vs law (11), closed loop 0.3 s, max |dq| [rad]", dq)
        # the per-sample torque differs by < 0.5 % (test above) over a 0.1 rad transient
        assert dq < 5e-3 * 0.1


@pytest.mark.parametrize("name", ["nmpc_ipopt", "nmpc_rti"])
def test_nmpc_controller_convention(name):
    """evaluate is pure, set_state rolls back; RTI to rounding (qpOASES hot start)."""
    sc = peer_of(TIGHT, name)
    c = sc.controller()
    assert isinstance(c, NmpcController)
    ref = sc.reference.sampler(sc.Ts)
    y = [0.1, 0.1]
    c.step(y, *ref.at(0))
    state = c.get_state()
    same = (lambda a, b: a == b) if name == "nmpc_ipopt" else (
        lambda a, b: np.allclose(a, b, rtol=1e-12, atol=0.0))
    a = c.evaluate(y, *ref.at(1))[0]
    assert same(c.evaluate(y, *ref.at(1))[0], a) and c.get_state() == state
    tau = c.step(y, *ref.at(1))
    assert c.get_state() != state and c.warm is not None
    c.set_state(state)
    assert same(c.step(y, *ref.at(1)), tau)


def test_nmpc_validates_its_settings():
    sc = TIGHT
    for kw, name in (({"N": 3}, "N"), ({"moves": 0}, "moves"), ({"solver": "snopt"}, "solver"),
                     ({"rk4_steps": 0}, "rk4_steps"), ({"tau_max": (1.0, -1.0)}, "tau_max")):
        with pytest.raises(ParameterError, match=name):
            ArmNmpc(sc.model, sc.h, sc.Q1, sc.Q2, sc.R, **kw)
    with pytest.raises(ParameterError, match="integral"):
        peer_of(presets.get("arm-integral-tight"), "nmpc_ipopt").controller()
    assert math.isinf(solver("rti").tau_max[0])

"""Sampled controllers: evaluate is pure, state round trips, reset restores the start."""

import numpy as np

from taylor_npc import presets
from taylor_npc.control.simulate import simulate


def drive(ctrl, plant, ref, k0, k1, Ts):
    out = []
    for k in range(k0, k1):
        y = plant.x[:2] if ctrl.observer else plant.x
        tau = ctrl.step(y, *ref.at(k))
        plant.advance(tau, Ts)
        out.append(tau)
    return np.array(out)


def test_evaluate_does_not_change_the_state():
    sc = presets.get("arm-integral-tight")
    ctrl = sc.controller()
    ctrl.step([0.1, 0.1], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0])
    before = ctrl.get_state()
    a = ctrl.evaluate([0.11, 0.09], [0.01, 0.0], [0.1, 0.0], [1.0, 0.0])
    b = ctrl.evaluate([0.11, 0.09], [0.01, 0.0], [0.1, 0.0], [1.0, 0.0])
    assert a == b
    assert ctrl.get_state() == before


def test_state_roundtrip_reproduces_the_trajectory_exactly():
    sc = presets.get("arm-integral-tight")
    ctrl, plant, ref = sc.controller(), sc.plant_integrator(), sc.reference.sampler(sc.Ts)
    drive(ctrl, plant, ref, 0, 200, sc.Ts)
    saved_c, saved_p = ctrl.get_state(), plant.get_state()
    first = drive(ctrl, plant, ref, 200, 400, sc.Ts)
    ctrl.set_state(saved_c)
    plant.set_state(saved_p)
    again = drive(ctrl, plant, ref, 200, 400, sc.Ts)
    assert np.array_equal(first, again)


def test_reset_returns_to_the_start_and_matches_the_simulator():
    sc = presets.get("arm-nominal-tight").with_(t_final=0.2)
    ctrl, plant, ref = sc.controller(), sc.plant_integrator(), sc.reference.sampler(sc.Ts)
    drive(ctrl, plant, ref, 0, 50, sc.Ts)
    ctrl.reset()
    plant.reset()
    taus = drive(ctrl, plant, ref, 0, 200, sc.Ts)
    sim = simulate(sc)
    assert np.array_equal(taus, sim["tau"][:200])

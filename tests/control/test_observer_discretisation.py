"""The observer's discretisation against the continuous observer (33) (issue 16, point 3).

Reference: a tight-tolerance ``solve_ivp`` of the continuous observer (33) driven by the
same held torque and the same measurement polynomial between samples as the sampled
observer; the samples come from a closed-loop run of the nominal arm.
"""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from taylor_npc import presets
from taylor_npc.control.errors import ParameterError
from taylor_npc.control.observer import GauthierObserver
from taylor_npc.control.simulate import simulate


@pytest.fixture(scope="module")
def samples():
    sc = presets.get("arm-nominal-tight").with_(t_final=0.6)
    r = simulate(sc)
    assert r.error is None
    return sc, r


def _drive(sc, r, obs, continuous: bool, k0=300, n=100):
    """Run ``obs`` (or its continuous ODE) over samples k0..k0+n of run ``r``."""
    x = np.array(r["x_hat"][k0])
    hist = [list(r["q"][k]) for k in range(k0 - 3, k0 + 1)]
    for k in range(k0, k0 + n):
        hist = (hist + [list(r["q"][k + 1])])[-obs.history:]
        tau = list(r["tau"][k])
        if continuous:
            (p0, p1, p2, p3), (s0, s1, s2, s3) = obs.measurement_polynomial(hist, obs.interpolation)

            def f(t, z):
                u = t / sc.Ts
                y = (p0 + u * (p1 + u * (p2 + u * p3)), s0 + u * (s1 + u * (s2 + u * s3)))
                return obs.rhs(z, y, tau)

            x = solve_ivp(f, (0.0, sc.Ts), x, method="DOP853", rtol=1e-13, atol=1e-15).y[:, -1]
        else:
            x = np.array(obs.advance_history(list(x), hist, tau, sc.Ts))
    return x


@pytest.mark.parametrize("interpolation", ["linear", "cubic"])
@pytest.mark.parametrize("theta", [50.0, 200.0, 1000.0])
def test_substeps_reach_the_continuous_observer(samples, theta, interpolation):
    sc, r = samples
    n = math.ceil(theta * sc.Ts / 0.025)  # the rule docs/derivation.md section 6 gives
    fine = GauthierObserver(sc.model, theta, substeps=n, interpolation=interpolation)
    ref = _drive(sc, r, fine, continuous=True)
    err = np.abs(_drive(sc, r, fine, continuous=False) - ref).max()
    default = GauthierObserver(sc.model, theta, interpolation=interpolation)
    err_default = np.abs(_drive(sc, r, default, continuous=False) - ref).max()
    print(f"theta = {theta:g}, {interpolation}: {n} sub-steps {err:.2e}, default "
          f"({default.substeps(sc.Ts)} sub-step(s)) {err_default:.2e}")
    assert err < 1e-9


def test_cubic_measurement_lowers_the_estimation_floor():
    """Against the true state: the line through two samples leaves an O(Ts^2) floor."""
    floors = {}
    for interp in ("linear", "cubic"):
        sc = presets.get("arm-nominal-tight").with_(theta=200.0, t_final=1.2, observer_substeps=4,
                                                    observer_interpolation=interp)
        r = simulate(sc)
        late = r.t >= 1.0
        floors[interp] = np.abs(r["x_hat"][late, :2] - r["q"][late]).max()
    print(f"theta = 200, max |q_hat - q| for t >= 1 s: {floors}")
    assert floors["cubic"] < 1e-3 * floors["linear"]


def test_bad_substeps_and_interpolation_name_the_option():
    with pytest.raises(ParameterError, match="observer_substeps"):
        GauthierObserver(presets.get("arm-nominal-tight").model, 50.0, substeps=2.5)
    with pytest.raises(ParameterError, match="interpolation"):
        GauthierObserver(presets.get("arm-nominal-tight").model, 50.0, interpolation="spline")

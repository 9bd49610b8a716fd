"""The two readings of the unicycle reference (29) (erratum 7, derivation section 9)."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from taylor_npc.control.errors import ParameterError
from taylor_npc.control.references import UnicycleReference
from taylor_npc.control.scenarios import UnicycleScenario
from taylor_npc.control.simulate import simulate
from taylor_npc.control.unicycle_residual import literal_residual


def _run(reading: str, d: float = 0.5, t_final: float = 3.0):
    sc = UnicycleScenario().with_(**{"plant.d": d, "d_model": d, "reference.reading": reading,
                                     "reference.d": d, "t_final": t_final})
    r = simulate(sc)
    assert r.error is None
    return r


@pytest.mark.parametrize("reading", ["literal", "offset"])
def test_closed_form_reference_integrates_its_own_velocity(reading):
    ref = UnicycleReference(x0=0.3, y0=-1.0, theta0=0.7, reading=reading, d=0.5)
    sol = solve_ivp(lambda t, z: ref.evaluate(t)[1], (0.0, 2.0), ref.evaluate(0.0)[0],
                    rtol=1e-12, atol=1e-12, t_eval=[2.0])
    np.testing.assert_allclose(sol.y[:, -1], ref.evaluate(2.0)[0], atol=1e-9)


def test_offset_reading_is_tracked_with_no_residual():
    r = _run("offset")
    late = r["e_r"][r.t >= 2.0]
    print(f"offset reading: max e_r for t >= 2 s = {late.max():.3g} m")
    assert late.max() < 1e-4


@pytest.mark.parametrize("d", [0.5, 0.25])
def test_literal_reading_residual_equals_the_relative_equilibrium(d):
    r = _run("literal", d, t_final=4.0)
    tail = r.t >= 3.0
    e_r = r["e_r"][tail].mean()
    e_theta = (r["Z"][:, 2] - r["Z_ref"][:, 2])[tail].mean()
    est = literal_residual(0.01, 1e4, 1e4, d, 15.0, 4.0)
    print(f"d = {d}: e_r = {e_r:.6g} m (estimate {est.e_r:.6g}), e_theta = {e_theta:.6g} rad "
          f"(estimate {est.e_theta:.6g}), leading order {est.leading_order:.6g}")
    # Sampling at Ts = 1 ms and R = 1e-7 are what the estimate leaves out.
    assert e_r == pytest.approx(est.e_r, rel=2e-3)
    assert e_theta == pytest.approx(est.e_theta, rel=2e-3)
    # The position error is mostly cross-track and follows from the heading error.
    assert abs(est.cross) > 5 * abs(est.along)
    assert est.e_r == pytest.approx(abs(est.e_theta) / d, rel=0.05)


def test_readings_coincide_without_offset():
    a = UnicycleReference(reading="literal", d=0.0).evaluate(1.3)
    b = UnicycleReference(reading="offset", d=0.0).evaluate(1.3)
    assert a == b
    assert literal_residual(0.01, 1e4, 1e4, 0.0, 15.0, 4.0).e_r < 1e-12


def test_unknown_reading_names_the_field():
    with pytest.raises(ParameterError, match="reading"):
        UnicycleReference(reading="offset-point")

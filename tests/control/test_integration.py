"""The plant integrator: exact solutions, tolerance scaling, and the simulator's integration error."""

import math

import numpy as np
import pytest

from conftest import report
from taylor_npc import presets
from taylor_npc.control.errors import DivergenceError, NonFiniteError
from taylor_npc.control.integrators import dopri5_interval
from taylor_npc.control.plant import PlantIntegrator
from taylor_npc.control.simulate import simulate


def oscillator(t, y):
    return [y[1], -25.0 * y[0]]


@pytest.mark.parametrize("rtol", [1e-6, 1e-9])
def test_dopri5_against_the_exact_harmonic_oscillator(rtol):
    y, _, n = dopri5_interval(oscillator, 0.0, [1.0, 0.0], 2.0, rtol, rtol * 1e-2)
    exact = [math.cos(10.0), -5.0 * math.sin(10.0)]
    err = max(abs(a - b) for a, b in zip(y, exact))
    report(f"dopri5 rtol={rtol:g}: global error, steps", (err, n))
    assert err < 200 * rtol  # global error of a 20-period-long run stays within a few hundred local tolerances


def test_dopri5_handles_exponential_growth_and_divergence():
    y, _, _ = dopri5_interval(lambda t, y: [y[0]], 0.0, [1.0], 1.0, 1e-10, 1e-12)
    assert y[0] == pytest.approx(math.e, rel=1e-9)
    with pytest.raises(DivergenceError):
        dopri5_interval(lambda t, y: [y[0] ** 2], 0.0, [1.0], 2.0, 1e-8, 1e-10)
    with pytest.raises(NonFiniteError):
        dopri5_interval(lambda t, y: [float("nan")], 0.0, [1.0], 1.0, 1e-8, 1e-10)


def test_piecewise_integration_equals_one_long_interval():
    p = PlantIntegrator(lambda x, u: [x[1], u[0] - x[0]], [1.0, 0.0], 1e-11, 1e-13)
    for _ in range(100):
        p.advance([0.5], 0.01)
    y, _, _ = dopri5_interval(lambda t, x: [x[1], 0.5 - x[0]], 0.0, [1.0, 0.0], 1.0, 1e-11, 1e-13)
    np.testing.assert_allclose(p.x, y, atol=1e-9)
    exact = [0.5 + 0.5 * math.cos(1.0), -0.5 * math.sin(1.0)]
    np.testing.assert_allclose(p.x, exact, atol=1e-9)


@pytest.mark.parametrize("name", ["arm-nominal-tight", "arm-mismatch-tight", "unicycle"])
def test_simulator_integration_error_is_small(name):
    """Default tolerances (1e-8, 1e-10) against 1e-12: the error the comparisons of issue 4 inherit."""
    sc = presets.get(name).with_(t_final=1.0)
    ref = simulate(sc.with_(rtol=1e-12, atol=1e-14))
    res = simulate(sc)
    key = "Z" if sc.kind == "unicycle" else "q"
    err = np.abs(res[key] - ref[key]).max()
    report(f"{name}: max state difference, default vs tight tolerances", err)
    assert err < 1e-6

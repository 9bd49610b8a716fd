"""The linearised integral loop (control/integral_loop.py) against closed forms."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from taylor_npc.control import presets
from taylor_npc.control.errors import ParameterError
from taylor_npc.control.integral_loop import linearised_poles


def test_matched_loop_with_measured_velocities_has_the_poles_of_law_23():
    """No mismatch, no friction, R = 0, measured velocities: law (23) makes
    alpha_3 e''' + alpha_2 e'' + alpha_1 e' + alpha_0 e = 0 for e0 (each joint), so the
    Jacobian's eigenvalues are the roots of that cubic, twice."""
    sc = presets.get("arm-integral-tight")
    sc = sc.with_(plant=replace(sc.model), observer=False, R=(0.0, 0.0))
    poles = linearised_poles(sc)
    h, Q0, Q1, Q2 = sc.h, sc.Q0[0], sc.Q1[0], sc.Q2[0]
    # the exact alpha_k of docs/derivation.md section 2, typed from the closed forms
    a0 = h**4 / 24 * Q0
    a1 = h**5 / 30 * Q0 + h**3 / 6 * Q1
    a2 = h**6 / 72 * Q0 + h**4 / 8 * Q1 + h**4 / 4 * Q2
    a3 = h**7 / 252 * Q0 + h**5 / 20 * Q1 + h**5 / 5 * Q2
    roots = np.roots([a3, a2, a1, a0])
    got = list(poles.eigenvalues)
    for w in np.concatenate([roots, roots]):  # each root twice, matched to the nearest
        k = int(np.argmin([abs(g - w) for g in got]))
        assert abs(got.pop(k) - w) < 1e-6 * abs(w), (w, poles.eigenvalues)
    assert not got
    assert poles.residual < 1e-10


def test_the_equilibrium_is_at_the_reference_whatever_the_mismatch():
    poles = linearised_poles(presets.get("arm-integral-tight"))
    z = poles.equilibrium
    assert np.allclose(z[:2], [1.5, 1.5], atol=1e-9) and np.allclose(z[2:4], 0.0, atol=1e-9)
    # the nominal-model observer does not sit at the state: its model bias (section 6)
    assert abs(z[7]) > 0.5


def test_printed_coefficients_integrate_about_twice_as_fast():
    """Erratum 1: the printed Q0 parts of alpha_0..alpha_2 are twice the exact ones."""
    sc = presets.get("arm-integral-tight")
    exact = linearised_poles(sc).slowest()
    printed = linearised_poles(sc.with_(coefficients="printed")).slowest()
    assert 1.8 < printed.real / exact.real < 2.2


def test_the_loop_needs_integral_action():
    with pytest.raises(ParameterError, match="Q0"):
        linearised_poles(presets.get("arm-mismatch-tight"))

"""References: the arm's smooth step through the prefilter and the unicycle's circle."""

import math

import numpy as np
import pytest

from taylor_npc.control.errors import ParameterError
from taylor_npc.control.references import ArmReference, UnicycleReference


def test_bounded_setpoint_is_a_smooth_step_to_1_5():
    ref = ArmReference()
    assert ref.setpoint(0.0) == 0.0
    assert ref.setpoint(10.0) == pytest.approx(1.5, abs=1e-12)
    t = 0.3
    assert ref.setpoint(t) == pytest.approx(1.5 * (1 - math.exp(-5 * t) * (1 + 5 * t)))
    # the printed reading (erratum 2) is selectable and unbounded
    assert ArmReference(reading="printed").setpoint(10.0) > 50.0


def test_prefiltered_reference_is_consistent():
    ref = ArmReference(w2=7.0)
    q, qd, qdd = ref.evaluate(0.0)
    assert q == [0.0, 0.0] and qd == [0.0, 0.0]
    dt = 1e-5
    for t in (0.05, 0.3, 1.0):
        q_m, qd_m, _ = ref.evaluate(t - dt)
        q_p, qd_p, _ = ref.evaluate(t + dt)
        _, qd_c, qdd_c = ref.evaluate(t)
        np.testing.assert_allclose((np.subtract(q_p, q_m)) / (2 * dt), qd_c, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose((np.subtract(qd_p, qd_m)) / (2 * dt), qdd_c, rtol=1e-6, atol=1e-8)
    q_end, qd_end, _ = ref.evaluate(20.0)
    np.testing.assert_allclose(q_end, [1.5, 1.5], rtol=1e-10)


def test_prefilter_matches_its_ode():
    """q_ddot = w^2 (r - q) - 2 xi w q_dot, the prefilter of Section 3.2."""
    ref = ArmReference(xi=0.7, w1=10.0, w2=4.0)
    for t in (0.1, 0.5, 2.0):
        q, qd, qdd = ref.evaluate(t)
        r = ref.setpoint(t)
        for j, w in enumerate((ref.w1, ref.w2)):
            assert qdd[j] == pytest.approx(w * w * (r - q[j]) - 2 * ref.xi * w * qd[j], rel=1e-9)


def test_sampler_equals_direct_evaluation():
    ref = ArmReference()
    s = ref.sampler(1e-3)
    for k in list(range(0, 50)) + [700, 701, 3]:
        np.testing.assert_allclose(s.at(k), ref.evaluate(k * 1e-3), rtol=1e-9, atol=1e-12)


def test_unicycle_reference_is_the_circle_of_29():
    ref = UnicycleReference(v_ref=15.0, w_ref=4.0, x0=1.0, y0=-2.0, theta0=0.3)
    rho = 15.0 / 4.0
    cx, cy = 1.0 - rho * math.sin(0.3), -2.0 + rho * math.cos(0.3)
    dt = 1e-6
    for t in (0.0, 0.4, 2.0):
        Z, Zd = ref.evaluate(t)
        assert math.hypot(Z[0] - cx, Z[1] - cy) == pytest.approx(rho, rel=1e-12)
        Zp, _ = ref.evaluate(t + dt)
        Zm, _ = ref.evaluate(t - dt)
        np.testing.assert_allclose(np.subtract(Zp, Zm) / (2 * dt), Zd, rtol=1e-6)
        assert Zd == pytest.approx([15 * math.cos(Z[2]), 15 * math.sin(Z[2]), 4.0])


@pytest.mark.parametrize("kw,name", [({"w1": 0.0}, "w1"), ({"xi": -1.0}, "xi"), ({"reading": "x"}, "reading")])
def test_bad_reference_parameters(kw, name):
    with pytest.raises(ParameterError, match=f"^{name}"):
        ArmReference(**kw)


def test_numpy_expm_agrees_with_scipy_on_the_reference_system():
    """taylor_npc.control.matrix_exp.expm (numpy only, so FMUs carry no scipy) against
    scipy.linalg.expm to 1e-12 relative, on the paper's system over the times and steps
    the FMU uses and on random well-scaled matrices."""
    import numpy as np
    from scipy.linalg import expm as scipy_expm

    from taylor_npc.control.matrix_exp import expm
    from taylor_npc.control.references import ArmReference

    A, X0 = ArmReference()._system()
    for t in (0.0, 1e-6, 1e-4, 1e-3, 2e-3, 0.01, 0.1, 0.5, 1.0, 3.0):
        ours, ref = expm(A * t), scipy_expm(A * t)
        assert np.abs(ours - ref).max() <= 1e-12 * max(1.0, np.abs(ref).max()), t
    rng = np.random.default_rng(20051)
    for _ in range(100):
        M = rng.normal(size=(6, 6)) * rng.uniform(1e-3, 1.0)
        ours, ref = expm(M), scipy_expm(M)
        assert np.abs(ours - ref).max() <= 1e-12 * np.abs(ref).max()


def test_core_fmu_modules_import_no_scipy():
    """What the FMUs bundle (the controllers, references, plants) runs on numpy alone."""
    import subprocess
    import sys
    code = ("import sys; import taylor_npc.control.scenarios, taylor_npc.peers.scenarios; "
            "import taylor_npc.control.references as r; "
            "s = taylor_npc.control.scenarios.ArmScenario(); c = s.controller(); "
            "r.ArmReferenceEvaluator(s.reference).at(0.1); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]", out

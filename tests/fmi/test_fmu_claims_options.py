"""The options of issue 16 through fmpy: the offset reading of UnicycleReference.fmu and
the observer discretisation of ArmController.fmu, each against the core."""
import pytest

pytest.importorskip("fmpy")

from fmpy_tools import OK, Instance  # noqa: E402
from taylor_npc import presets  # noqa: E402
from taylor_npc.control.references import UnicycleReference  # noqa: E402
from taylor_npc.control.simulate import simulate_arm  # noqa: E402

UNI_REF = ["x_ref", "y_ref", "theta_ref", "x_dot_ref", "y_dot_ref", "theta_dot_ref"]


def test_offset_reading_fmu_equals_core(fmus):
    ref = Instance(fmus["UnicycleReference"], "ref")
    assert ref.initialize(v_ref=12.0, w_ref=3.0, theta_ref0=0.4, offset_reading=True, d=0.3) == OK
    core = UnicycleReference(v_ref=12.0, w_ref=3.0, theta0=0.4, reading="offset", d=0.3)
    literal = UnicycleReference(v_ref=12.0, w_ref=3.0, theta0=0.4)
    t = 0.0
    for k in range(50):
        Z, Zd = core.evaluate(t)
        assert ref.get(UNI_REF) == Z + Zd
        if k:
            assert Z != literal.evaluate(t)[0]  # the flag took effect
        assert ref.step(k * 0.01, 0.01) == OK
        t = k * 0.01 + 0.01  # the FMU's communication point, rounded as it rounds it
    ref.free()


def test_observer_options_fmu_equals_core(fmus):
    sc = presets.get("arm-nominal-tight").with_(t_final=0.05, theta=200.0, observer_substeps=4,
                                                observer_interpolation="cubic")
    core = simulate_arm(sc)
    default = simulate_arm(sc.with_(observer_substeps=0, observer_interpolation="linear"))
    ctrl = Instance(fmus["ArmController"], "ctrl")
    assert ctrl.initialize(R_11=1e-12, R_22=1e-12, theta=200.0, observer_substeps=4.0,
                           observer_cubic=True) == OK
    for k in range(core.t.size - 1):
        ctrl.set(q1=core["q"][k, 0], q2=core["q"][k, 1], q_ref1=core["q_ref"][k, 0],
                 q_ref2=core["q_ref"][k, 1], q_dot_ref1=core["q_dot_ref"][k, 0],
                 q_dot_ref2=core["q_dot_ref"][k, 1], q_ddot_ref1=core["q_ddot_ref"][k, 0],
                 q_ddot_ref2=core["q_ddot_ref"][k, 1])
        assert ctrl.get(["tau1", "tau2"]) == list(core["tau"][k])
        assert ctrl.step(k * sc.Ts, sc.Ts) == OK
    assert abs(core["x_hat"][-2] - default["x_hat"][-2]).max() > 0  # the options took effect
    ctrl.free()


def test_bad_observer_substeps_is_an_error(fmus):
    ctrl = Instance(fmus["ArmController"], "ctrl")
    ctrl.initialize(observer_substeps=2.5)
    assert ctrl.step(0.0, 1e-3) != OK
    assert any("observer_substeps must be an integer" in e for e in ctrl.errors())
    ctrl.free()

"""Each FMU driven through fmpy against a direct call of the taylor_npc core, plus the
FMI behaviour a master relies on: feedthrough, sampling, independent instances,
fmi2Reset, FMU state rollback and serialisation, bad values."""
import math

import numpy as np
import pytest

pytest.importorskip("fmpy")

from fmpy_tools import ERROR, OK, Instance  # noqa: E402
from taylor_npc import presets  # noqa: E402
from taylor_npc.control.references import (ArmReference, ArmReferenceEvaluator,  # noqa: E402
                                           UnicycleReference)
from taylor_npc.control.simulate import simulate_arm, simulate_unicycle  # noqa: E402

ARM_OUT = ["tau1", "tau2"]
ARM_STATE = ["q1", "q2", "q_dot1", "q_dot2"]
ARM_REF = ["q_ref1", "q_ref2", "q_dot_ref1", "q_dot_ref2", "q_ddot_ref1", "q_ddot_ref2"]
UNI_REF = ["x_ref", "y_ref", "theta_ref", "x_dot_ref", "y_dot_ref", "theta_dot_ref"]


def arm_model_parameters(p, prefix=""):
    return {n: getattr(p, n) for n in ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2", "g")}


def arm_controller_parameters(sc):
    """FMU parameter values that describe ArmScenario ``sc``'s controller."""
    tau_max = sc.tau_max or (0.0, 0.0)
    out = dict(h=sc.h, Q1_11=sc.Q1[0], Q1_22=sc.Q1[1], Q2_11=sc.Q2[0], Q2_22=sc.Q2[1],
               R_11=sc.R[0], R_22=sc.R[1], theta=sc.theta, Ts=sc.Ts,
               tau_max1=tau_max[0] or 0.0, tau_max2=tau_max[1] or 0.0,
               integral=sc.Q0 is not None, observer=sc.observer,
               printed_alpha=sc.coefficients == "printed", ping=sc.method == "ping",
               q_hat0_1=sc.x_hat0[0], q_hat0_2=sc.x_hat0[1], q_dot_hat0_1=sc.x_hat0[2],
               q_dot_hat0_2=sc.x_hat0[3], **arm_model_parameters(sc.model))
    if sc.Q0 is not None:
        out.update(Q0_11=sc.Q0[0], Q0_22=sc.Q0[1])
    return out


def two_link_arm_parameters(sc):
    p = sc.plant
    out = {n: getattr(p, n) for n in ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2", "g",
                                      "delta_m2", "delta_l2", "delta_I2", "f_v", "f_c",
                                      "coulomb_width")}
    out.update(q1_0=sc.x0[0], q2_0=sc.x0[1], q_dot1_0=sc.x0[2], q_dot2_0=sc.x0[3],
               rtol=sc.rtol, atol=sc.atol)
    return out


def samples(sc):
    return int(round(sc.t_final / sc.Ts))


ARM_SCENARIOS = {
    "nominal-printed": presets.get("arm-nominal-printed").with_(t_final=1.0),
    "integral-tight-mismatch": presets.get("arm-integral-tight").with_(t_final=1.0),
    "measured-velocities": presets.get("arm-nominal-tight").with_(t_final=1.0, observer=False),
    "printed-alpha-saturated": presets.get("arm-integral-tight-printed-alpha").with_(
        t_final=1.0, tau_max=(300.0, 100.0)),
}


# --------------------------------------------------------- each FMU vs the core
@pytest.mark.parametrize("key", sorted(ARM_SCENARIOS))
def test_arm_controller_fmu_equals_core_controller(fmus, key):
    """ArmController.fmu in the core's loop (core plant and reference) reproduces
    simulate_arm bit for bit: the FMU is the core behind FMI."""
    sc = ARM_SCENARIOS[key]
    core = simulate_arm(sc)
    ctl = Instance(fmus["ArmController"], "ctl")
    assert ctl.initialize(**arm_controller_parameters(sc)) == OK
    plant, ref = sc.plant_integrator(), sc.reference.sampler(sc.Ts)
    taus = []
    for k in range(samples(sc) + 1):
        x = plant.x
        r = ref.at(k)
        ctl.set(**dict(zip(ARM_STATE, x)), **dict(zip(ARM_REF, r[0] + r[1] + r[2])))
        tau = ctl.get(ARM_OUT)
        taus.append(tau)
        if k < samples(sc):
            assert ctl.step(k * sc.Ts, sc.Ts) == OK, ctl.messages
            plant.advance(tau, sc.Ts)
    ctl.free()
    assert core.error is None
    np.testing.assert_array_equal(np.array(taus), core["tau"])


@pytest.mark.parametrize("key", ["nominal-printed", "integral-tight-mismatch"])
def test_two_link_arm_fmu_equals_core_plant(fmus, key):
    sc = ARM_SCENARIOS[key]
    core = simulate_arm(sc)
    arm = Instance(fmus["TwoLinkArm"], "arm")
    assert arm.initialize(**two_link_arm_parameters(sc)) == OK
    ctrl, ref = sc.controller(), sc.reference.sampler(sc.Ts)
    qs = []
    for k in range(samples(sc) + 1):
        x = arm.get(ARM_STATE)
        qs.append(x)
        q_ref, qd_ref, qdd_ref = ref.at(k)
        tau = ctrl.step(x[:2] if sc.observer else x, q_ref, qd_ref, qdd_ref)
        if k < samples(sc):
            arm.set(tau1=tau[0], tau2=tau[1])
            assert arm.step(k * sc.Ts, sc.Ts) == OK, arm.messages
    assert arm.get(["n_steps"])[0] == core.plant_steps
    arm.free()
    np.testing.assert_array_equal(np.array(qs)[:, :2], core["q"])
    np.testing.assert_array_equal(np.array(qs)[:, 2:], core["q_dot"])


def test_arm_reference_fmu_equals_core(fmus):
    """Bitwise equal to the core's evaluator driven at the same times, and equal to the
    direct matrix exponential expm(A t) X0 to rounding."""
    ref = Instance(fmus["ArmReference"], "ref")
    assert ref.initialize() == OK
    core = ArmReference()
    evaluator = ArmReferenceEvaluator(core)
    dt, t = 7e-3, 0.0
    for k in range(200):
        q, qd, qdd = evaluator.at(t)  # t as the FMU sees it: t_k + dt at the step's end
        got = ref.get(ARM_REF + ["r"])
        assert got == q + qd + qdd + [core.setpoint(t)]
        direct = sum(core.evaluate(t), [])
        np.testing.assert_allclose(got[:6], direct, rtol=1e-12, atol=1e-12)
        assert ref.step(k * dt, dt) == OK
        t = k * dt + dt
    ref.free()


def test_arm_reference_printed_reading(fmus):
    ref = Instance(fmus["ArmReference"], "ref")
    assert ref.initialize(printed_reading=True, amplitude=2.0) == OK
    core = ArmReference(amplitude=2.0, reading="printed")
    evaluator = ArmReferenceEvaluator(core)
    for k in range(20):
        assert ref.step(k * 0.1, 0.1) == OK
        t = k * 0.1 + 0.1
        assert ref.get(["r", "q_ref2"]) == [core.setpoint(t), evaluator.at(t)[0][1]]
        assert evaluator.at(t)[0][1] == pytest.approx(core.evaluate(t)[0][1], rel=1e-12)
    ref.free()


def test_unicycle_reference_fmu_equals_core(fmus):
    ref = Instance(fmus["UnicycleReference"], "ref")
    assert ref.initialize(v_ref=10.0, w_ref=-2.0, y_ref0=1.0) == OK
    core = UnicycleReference(v_ref=10.0, w_ref=-2.0, y0=1.0)
    t = 0.0
    for k in range(100):
        Z, Zd = core.evaluate(t)
        assert ref.get(UNI_REF) == Z + Zd
        assert ref.step(k * 0.01, 0.01) == OK
        t = k * 0.01 + 0.01
    ref.free()


def unicycle_controller_parameters(sc):
    u_max = sc.u_max or (0.0, 0.0)
    return dict(h=sc.h, Q_11=sc.Q[0], Q_22=sc.Q[1], Q_33=sc.Q[2], R_11=sc.R[0],
                R_22=sc.R[1], d=sc.d_model, Ts=sc.Ts, v_max=u_max[0] or 0.0,
                w_max=u_max[1] or 0.0, wrap_angle=sc.wrap_angle)


UNICYCLE_SCENARIOS = {
    "paper": presets.get("unicycle").with_(t_final=1.0),
    "saturated-wrapped": presets.get("unicycle").with_(t_final=1.0, u_max=(30.0, 20.0),
                                                       wrap_angle=True),
}


@pytest.mark.parametrize("key", sorted(UNICYCLE_SCENARIOS))
def test_unicycle_controller_fmu_equals_core(fmus, key):
    sc = UNICYCLE_SCENARIOS[key]
    core = simulate_unicycle(sc)
    ctl = Instance(fmus["UnicycleController"], "ctl")
    assert ctl.initialize(**unicycle_controller_parameters(sc)) == OK
    plant = sc.plant_integrator()
    Us = []
    for k in range(samples(sc) + 1):
        Z_ref, Z_ref_dot = sc.reference.evaluate(k * sc.Ts)
        ctl.set(**dict(zip(["x", "y", "theta"], plant.x)),
                **dict(zip(UNI_REF, Z_ref + Z_ref_dot)))
        U = ctl.get(["v", "w"])
        Us.append(U)
        if k < samples(sc):
            assert ctl.step(k * sc.Ts, sc.Ts) == OK, ctl.messages
            plant.advance(U, sc.Ts)
    ctl.free()
    np.testing.assert_array_equal(np.array(Us), core["U"])


def test_unicycle_fmu_equals_core_plant(fmus):
    sc = UNICYCLE_SCENARIOS["paper"]
    core = simulate_unicycle(sc)
    uni = Instance(fmus["Unicycle"], "uni")
    assert uni.initialize(d=sc.plant.d, x_0=sc.x0[0], y_0=sc.x0[1], theta_0=sc.x0[2],
                          rtol=sc.rtol, atol=sc.atol) == OK
    ctrl = sc.controller()
    Zs = []
    for k in range(samples(sc) + 1):
        Z = uni.get(["x", "y", "theta"])
        Zs.append(Z)
        U = ctrl.step(Z, *sc.reference.evaluate(k * sc.Ts))
        if k < samples(sc):
            uni.set(v=U[0], w=U[1])
            assert uni.step(k * sc.Ts, sc.Ts) == OK, uni.messages
    uni.free()
    np.testing.assert_array_equal(np.array(Zs), core["Z"])


def run_arm_fmu_loop(fmus, sc):
    """ArmReference -> ArmController -> TwoLinkArm, Gauss-Seidel with feedthrough."""
    ref, ctl, arm = (Instance(fmus[n], n) for n in ("ArmReference", "ArmController",
                                                    "TwoLinkArm"))
    assert ref.initialize() == OK
    assert ctl.initialize(**arm_controller_parameters(sc)) == OK
    assert arm.initialize(**two_link_arm_parameters(sc)) == OK
    qs, taus = [], []
    for k in range(samples(sc) + 1):
        r, x = ref.get(ARM_REF), arm.get(ARM_STATE)
        ctl.set(**dict(zip(ARM_STATE, x)), **dict(zip(ARM_REF, r)))
        tau = ctl.get(ARM_OUT)
        qs.append(x[:2])
        taus.append(tau)
        if k < samples(sc):
            arm.set(tau1=tau[0], tau2=tau[1])
            for inst in (ref, ctl, arm):
                assert inst.step(k * sc.Ts, sc.Ts) == OK, inst.messages
    for inst in (ref, ctl, arm):
        inst.free()
    return np.array(qs), np.array(taus)


def test_three_fmu_loop_matches_core_simulation(fmus):
    """The whole loop in FMUs against simulate_arm. Not bitwise: ArmReference.fmu
    evaluates expm(A t) X0 at each t while the core's sampler propagates
    Phi^k X0; both are exact to rounding (1e-16 relative) and the loop is stable."""
    sc = ARM_SCENARIOS["integral-tight-mismatch"]
    core = simulate_arm(sc)
    qs, taus = run_arm_fmu_loop(fmus, sc)
    np.testing.assert_allclose(qs, core["q"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(taus, core["tau"], rtol=1e-10, atol=1e-9)


# ------------------------------------------------------------ FMI behaviour
def test_controller_outputs_have_direct_feedthrough(fmus):
    ctl = Instance(fmus["ArmController"], "ctl")
    assert ctl.initialize() == OK
    before = ctl.get(ARM_OUT)
    ctl.set(q_ref1=0.5)  # no doStep in between
    after = ctl.get(ARM_OUT)
    assert after != before
    ctl.set(q_ref1=0.0)
    assert ctl.get(ARM_OUT) == before
    ctl.free()


def test_plant_outputs_have_no_direct_feedthrough(fmus):
    arm = Instance(fmus["TwoLinkArm"], "arm")
    assert arm.initialize() == OK
    before = arm.get(ARM_STATE)
    arm.set(tau1=500.0, tau2=-200.0)
    assert arm.get(ARM_STATE) == before
    assert arm.step(0.0, 1e-3) == OK
    assert arm.get(ARM_STATE) != before
    arm.free()


def test_controller_holds_output_between_samples(fmus):
    """Communication step Ts/2: samples at even points only, zero-order hold between;
    the torques equal the core controller's at the sample instants."""
    sc = ARM_SCENARIOS["nominal-printed"].with_(t_final=0.1)
    ctl = Instance(fmus["ArmController"], "ctl")
    assert ctl.initialize(**arm_controller_parameters(sc)) == OK
    core_ctrl = sc.controller()
    rng = np.random.default_rng(3)
    held = None
    for j in range(2 * samples(sc)):
        y = (rng.normal(size=4) * 0.1).tolist()
        r = (rng.normal(size=6) * 0.1).tolist()
        ctl.set(**dict(zip(ARM_STATE, y)), **dict(zip(ARM_REF, r)))
        tau = ctl.get(ARM_OUT)
        if j % 2 == 0:  # sample instant k = j / 2
            held = core_ctrl.step(y[:2], r[0:2], r[2:4], r[4:6])
        assert tau == held
        assert ctl.step(j * sc.Ts / 2, sc.Ts / 2) == OK
    ctl.free()


def test_two_instances_are_independent(fmus):
    sc = ARM_SCENARIOS["nominal-printed"].with_(t_final=0.2)
    a = Instance(fmus["ArmController"], "a")
    b = Instance(fmus["ArmController"], "b", unzip_dir=a.unzip_dir)
    assert a.initialize(h=0.01) == OK
    assert b.initialize(h=0.02) == OK

    def inputs(k):
        return {"q1": 0.1 + 0.01 * k, "q2": 0.1, "q_ref1": 0.3, "q_dot_ref2": 0.1 * k}

    out_a, out_b = [], []
    for k in range(samples(sc)):  # interleaved
        a.set(**inputs(k))
        b.set(**inputs(2 * k))
        out_a.append(a.get(ARM_OUT))
        out_b.append(b.get(ARM_OUT))
        assert a.step(k * sc.Ts, sc.Ts) == OK and b.step(k * sc.Ts, sc.Ts) == OK
    for inst, h, scale, interleaved in ((a, 0.01, 1, out_a), (b, 0.02, 2, out_b)):
        inst.free()
        solo = Instance(fmus["ArmController"], "solo")
        assert solo.initialize(h=h) == OK
        for k in range(samples(sc)):
            solo.set(**inputs(scale * k))
            assert solo.get(ARM_OUT) == interleaved[k]
            assert solo.step(k * sc.Ts, sc.Ts) == OK
        solo.free()
    assert out_a != out_b


STEPPING = {  # (parameters at initialisation, inputs as a function of k, outputs)
    "ArmController": ({"integral": True}, lambda k: {"q1": 0.1 + 0.001 * k, "q2": 0.05,
                                                      "q_ref1": 0.2, "q_ddot_ref2": 0.3},
                      ["tau1", "tau2", "q_hat1", "q_dot_hat2", "e0_1"]),
    "UnicycleController": ({}, lambda k: {"x": 0.01 * k, "y": 4.0, "theta": -math.pi,
                                          "x_ref": 0.15 * k, "x_dot_ref": 15.0},
                           ["v", "w", "e_x"]),
    "ArmReference": ({}, lambda k: {}, ["r", "q_ref1", "q_dot_ref1", "q_ddot_ref2"]),
    "UnicycleReference": ({}, lambda k: {}, ["x_ref", "y_ref", "theta_ref"]),
    "TwoLinkArm": ({"f_v": 10.0, "f_c": 10.0}, lambda k: {"tau1": 150.0 + k, "tau2": 30.0},
                   ["q1", "q2", "q_dot1", "q_dot2", "n_steps"]),
    "Unicycle": ({}, lambda k: {"v": 1.0 + 0.1 * k, "w": 0.5}, ["x", "y", "theta"]),
    # the peers (issue 7): same interface as the controllers above
    "ComputedTorqueController": ({"integral": True},
                                 lambda k: {"q1": 0.1 + 0.001 * k, "q2": 0.05, "q_ref1": 0.2,
                                            "q_ddot_ref2": 0.3},
                                 ["tau1", "tau2", "q_hat1", "q_dot_hat2", "e0_1"]),
    "KanayamaController": ({"w_max": 20.0}, lambda k: {"x": 0.01 * k, "y": 4.0, "theta": -3.0,
                                                       "x_ref": 0.15 * k, "x_dot_ref": 15.0},
                           ["v", "w", "e_x"]),
    "NmpcController": ({}, lambda k: {"q1": 0.1 + 0.001 * k, "q2": 0.05, "q_ref1": 0.2,
                                      "q_ddot_ref2": 0.3},
                       ["tau1", "tau2", "q_hat1", "q_dot_hat2"]),
}
#: (steps before the state is taken, steps after): an NMPC step solves a nonlinear program
SPLIT = {"NmpcController": (10, 10)}
DT = 1e-3


def needs(name):
    """The FMU ``name`` can run here (NmpcController needs the [peers] extra)."""
    if name == "NmpcController":
        pytest.importorskip("casadi")


def run_steps(inst, name, k0, n):
    _, inputs, outputs = STEPPING[name]
    rows = []
    for k in range(k0, k0 + n):
        inst.set(**inputs(k))
        rows.append(inst.get(outputs))
        assert inst.step(k * DT, DT) == OK, inst.messages
        rows.append(inst.get(outputs))
    return rows


@pytest.mark.parametrize("name", sorted(STEPPING))
def test_reset_returns_to_the_start(fmus, name):
    needs(name)
    params = STEPPING[name][0]
    n = sum(SPLIT.get(name, (15, 15)))
    inst = Instance(fmus[name], name)
    assert inst.initialize(**params) == OK
    first = run_steps(inst, name, 0, n)
    assert inst.call(inst.slave.reset) == OK
    assert inst.initialize(**params) == OK
    assert run_steps(inst, name, 0, n) == first
    inst.free()


@pytest.mark.parametrize("name", sorted(STEPPING))
def test_state_rollback_and_serialisation_reproduce_the_trajectory(fmus, name):
    """Every FMU of the product, the peers' included: fmi2GetFMUstate/SetFMUstate roll
    back to the bit, and the serialised state restores it in a fresh instance that was
    initialised with the start values only (the state carries the parameters)."""
    needs(name)
    params = STEPPING[name][0]
    k0, n = SPLIT.get(name, (20, 30))
    inst = Instance(fmus[name], name)
    assert inst.initialize(**params) == OK
    run_steps(inst, name, 0, k0)
    state = inst.slave.getFMUstate()
    serialized = inst.slave.serializeFMUstate(state)
    after = run_steps(inst, name, k0, n)
    inst.slave.setFMUstate(state)
    assert run_steps(inst, name, k0, n) == after  # rollback, same instance
    inst.slave.freeFMUstate(state)

    other = Instance(fmus[name], "other")  # a fresh instance, from the bytes
    assert other.initialize() == OK
    restored = other.slave.deSerializeFMUstate(serialized)
    other.slave.setFMUstate(restored)
    assert run_steps(other, name, k0, n) == after
    other.slave.freeFMUstate(restored)
    assert inst.errors() == [] and other.errors() == []
    inst.free()
    other.free()


# ------------------------------------------------------------------ bad values
BAD = [  # (FMU, values set in initialisation, inputs set before the step, message, fix)
    ("ArmController", {"h": -1.0}, {}, "h must be a finite number > 0", {"h": 0.01}),
    ("ArmController", {"Q1_22": -5.0}, {}, "Q1_22 must be a finite number > 0", {"Q1_22": 200.0}),
    ("ArmController", {"R_11": -1e-8}, {}, "R_11 must be a finite number >= 0", {"R_11": 1e-8}),
    ("ArmController", {"Q0_11": -1.0, "integral": True}, {}, "Q0_11 must be a finite number > 0",
     {"Q0_11": 1e4}),
    ("ArmController", {"theta": 0.0}, {}, "theta must be a finite number > 0", {"theta": 50.0}),
    ("ArmController", {}, {"q1": math.nan}, "input q1 = nan is not finite", {"q1": 0.0}),
    ("ArmController", {}, {"q_ddot_ref2": math.inf}, "input q_ddot_ref2 = inf is not finite",
     {"q_ddot_ref2": 0.0}),
    ("ArmController", {"lc2": 0.0, "I2": 0.0}, {}, "inertia matrix M(q) is singular",
     {"lc2": 0.5, "I2": 5.0 / 12.0}),
    ("TwoLinkArm", {"lc2": 0.0, "I2": 0.0}, {"tau1": 1.0}, "inertia matrix M(q) is singular",
     {"lc2": 0.5, "I2": 5.0 / 12.0}),
    ("TwoLinkArm", {}, {"tau1": 1e30}, "the plant diverged", {"tau1": 0.0}),
    ("TwoLinkArm", {}, {"tau2": math.nan}, "input tau2 = nan is not finite", {"tau2": 0.0}),
    ("UnicycleController", {"h": 0.0}, {}, "h must be a finite number > 0", {"h": 0.01}),
    ("UnicycleController", {"Q_33": -1.0}, {}, "Q_33 must be a finite number > 0", {"Q_33": 1e4}),
    ("Unicycle", {}, {"v": math.inf}, "input v = inf is not finite", {"v": 1.0}),
    ("Unicycle", {"d": -0.5}, {}, "d must be a finite number >= 0", {"d": 0.5}),
    ("ArmReference", {"w1": -10.0}, {}, "w1 must be a finite number > 0", {"w1": 10.0}),
    ("UnicycleReference", {"v_ref": math.nan}, {}, "v_ref must be finite", {"v_ref": 15.0}),
]


@pytest.mark.parametrize("name,init,inputs,message,fix", BAD,
                         ids=[f"{b[0]}-{b[3][:24]}" for b in BAD])
def test_bad_value_is_an_error_with_one_clear_message(fmus, name, init, inputs, message, fix):
    """A bad parameter fails fmi2ExitInitializationMode, a bad input (or a diverging
    plant) fails fmi2DoStep, each with fmi2Error and one message naming the problem; the
    instance survives, and once the value is corrected it goes on."""
    inst = Instance(fmus[name], name)
    logged = len(inst.messages)
    status = inst.initialize(**init)
    if status == ERROR:  # a parameter the core refuses
        new = inst.messages[logged:]
        assert [s for s, _, _ in new if s >= ERROR] == [ERROR], new
        assert message in inst.errors()[0] and "fmi2ExitInitializationMode" in inst.errors()[0]
        inst.set(**fix)
        assert inst.call(inst.slave.exitInitializationMode) == OK, inst.messages[logged:]
    else:
        assert status == OK
        inst.set(**inputs)
        logged = len(inst.messages)
        assert inst.step(0.0, DT) == ERROR
        new = inst.messages[logged:]
        assert [s for s, _, _ in new] == [ERROR], new
        assert message in new[0][2] and "fmi2DoStep" in new[0][2], new
        assert inst.step(0.0, DT) == ERROR  # still bad: still refused, never fatal
        inst.set(**fix)
    assert inst.step(0.0, DT) == OK, inst.messages[logged:]
    assert all(math.isfinite(v) for v in inst.get(STEPPING[name][2]))
    inst.free()


def test_diverging_plant_keeps_its_last_good_state(fmus):
    arm = Instance(fmus["TwoLinkArm"], "arm")
    assert arm.initialize() == OK
    assert arm.step(0.0, DT) == OK
    good = arm.get(ARM_STATE)
    arm.set(tau1=1e30)
    assert arm.step(DT, DT) == ERROR
    assert arm.get(ARM_STATE) == good
    arm.free()


def test_fixed_parameter_and_unknown_reference_are_refused_without_crash(fmus):
    ctl = Instance(fmus["ArmController"], "ctl")
    assert ctl.initialize() == OK
    assert ctl.call(ctl.slave.setReal, [ctl.vr("Ts")], [0.5]) == ERROR
    assert ctl.get(["Ts"]) == [1e-3]
    assert any("Ts is a fixed parameter" in m for m in ctl.errors())
    assert ctl.call(ctl.slave.setReal, [ctl.vr("tau1")], [1.0]) == ERROR  # an output
    assert any("not a settable Real" in m for m in ctl.errors())
    assert ctl.call(ctl.slave.getReal, [99999]) == ERROR
    assert ctl.call(ctl.slave.setBoolean, [99999], [True]) == ERROR
    assert ctl.step(0.0, DT) == OK
    ctl.free()


@pytest.mark.parametrize("name", ["ArmController", "UnicycleController", "TwoLinkArm"])
@pytest.mark.parametrize("dt", [math.inf, math.nan, -1e-3, 0.0])
def test_bad_step_size_is_refused_not_looped_on(fmus, name, dt):
    """An infinite step used to spin the controllers' sample loop forever (found by the
    in-process property test); the export library refuses it before Python sees it."""
    inst = Instance(fmus[name], name)
    assert inst.initialize() == OK
    assert inst.step(0.0, dt) == ERROR
    assert any("communicationStepSize" in m for m in inst.errors())
    assert inst.step(0.0, DT) == OK
    inst.free()

"""The co-simulation master against the core simulator, and its handling of bad systems.

The master and the core run the same controller and plant code with the same
integrator and tolerances (rtol 1e-8, atol 1e-10), sampled at the same instants;
they differ only in floating-point order (the reference is propagated over the
communication step instead of per sample).  So the trajectories agree far below the
integration error: the tolerance 1e-9 rad (1e-9 relative on torques) is ten times the
measured integration error of the core against rtol = 1e-12 (test_integration.py:
up to 4e-10) and would catch any difference in sampling, ordering or a one-step delay
(those are 1e-4 rad and more).
"""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import report
from taylor_npc import presets
from taylor_npc.control.simulate import simulate

pytest.importorskip("fmpy")
from taylor_npc.cosim.master import AlgebraicLoopError, plan, run_system  # noqa: E402
from taylor_npc.fmi.description import describe_fmu  # noqa: E402
from taylor_npc.cosim.system import SystemFileError, load_system  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
SYSTEMS = ROOT / "studies" / "systems"
TOL = 1e-9


@pytest.fixture(scope="module")
def fmu_dir(fmus, tmp_path_factory, build_module, fmu_cache):
    d = next(iter(fmus.values())).parent
    build_module.build_fmu(ROOT / "tests" / "fmus" / "NanSource.py", d, cache=fmu_cache)
    return d


@pytest.fixture(autouse=True)
def _fmu_env(fmu_dir, monkeypatch):
    monkeypatch.setenv("TAYLOR_NPC_FMU_DIR", str(fmu_dir))


def arm_signals(r):
    s = r.signals
    return (np.c_[s["plant.q1"], s["plant.q2"]], np.c_[s["controller.tau1"], s["controller.tau2"]])


ARM_CASES = {
    "nominal, observer": ({}, "arm-nominal-tight", {}),
    "mismatch": (
        {"plant.delta_m2": 5.0, "plant.delta_l2": 0.3, "plant.delta_I2": 1 / 6, "plant.f_v": 10.0, "plant.f_c": 10.0},
        "arm-mismatch-tight", {},
    ),
    "integral action": (
        {"controller.integral": True, "plant.delta_m2": 5.0, "plant.delta_l2": 0.3, "plant.delta_I2": 1 / 6,
         "plant.f_v": 10.0, "plant.f_c": 10.0},
        "arm-integral-tight", {},
    ),
    "measured velocities": ({"controller.observer": False}, "arm-nominal-tight", {"observer": False}),
    "printed weights": ({"controller.R_11": 1e-8, "controller.R_22": 1e-8}, "arm-nominal-printed", {}),
}


@pytest.mark.parametrize("case", list(ARM_CASES))
def test_arm_cosimulation_matches_the_core(case):
    overrides, preset, changes = ARM_CASES[case]
    spec = load_system(SYSTEMS / "arm.yaml", overrides)
    r = run_system(spec, stop=1.5)
    assert r.error is None
    core = simulate(presets.get(preset).with_(t_final=1.5, **changes))
    q, tau = arm_signals(r)
    dq = np.abs(q - core["q"]).max()
    dtau = np.abs(tau - core["tau"]).max() / np.abs(core["tau"]).max()
    report(f"arm {case}: max |q_cosim - q_core| [rad], relative torque difference", (dq, dtau))
    assert r.t.shape == core.t.shape and np.allclose(r.t, core.t, rtol=0, atol=1e-12)
    assert dq < TOL and dtau < TOL
    x_hat = np.c_[[r.signals[f"controller.{n}"] for n in ("q_hat1", "q_hat2", "q_dot_hat1", "q_dot_hat2")]].T
    assert np.abs(x_hat - core["x_hat"]).max() < 1e-6 * max(1.0, np.abs(core["x_hat"]).max())


def test_unicycle_cosimulation_matches_the_core():
    r = run_system(load_system(SYSTEMS / "unicycle.yaml"))
    assert r.error is None
    core = simulate(presets.get("unicycle"))
    Z = np.c_[r.signals["plant.x"], r.signals["plant.y"], r.signals["plant.theta"]]
    U = np.c_[r.signals["controller.v"], r.signals["controller.w"]]
    report("unicycle: max |Z_cosim - Z_core|, relative input difference",
           (np.abs(Z - core["Z"]).max(), np.abs(U - core["U"]).max() / np.abs(core["U"]).max()))
    assert np.abs(Z - core["Z"]).max() < TOL
    assert np.abs(U - core["U"]).max() < TOL * np.abs(core["U"]).max()


def test_row_zero_holds_the_initial_values_and_odd_stop_times_end_exactly():
    spec = load_system(SYSTEMS / "arm.yaml")
    r = run_system(spec, stop=0.0105)
    assert r.error is None
    assert r.t[0] == 0.0 and r.t[-1] == pytest.approx(0.0105, abs=1e-15) and len(r.t) == 12
    assert r.signals["plant.q1"][0] == 0.1 and r.signals["plant.q_dot1"][0] == 0.0
    assert r.signals["reference.q_ref1"][0] == 0.0
    # the controller's first torque is computed from the initial inputs (x_hat(0) = 0)
    core = simulate(presets.get("arm-nominal-tight").with_(t_final=0.01))
    assert r.signals["controller.tau1"][0] == pytest.approx(core["tau"][0, 0], rel=1e-12)


def test_multirate_controller_every_second_step(tmp_path):
    """Controller at Ts = 2 ms on a 1 ms base step equals the core with Ts = 2 ms."""
    doc = base_doc()
    del doc["fmu_dir"]
    doc["components"]["controller"]["step_size"] = 0.002
    r = run_system(load_system(write_system(tmp_path, doc), {"controller.Ts": 0.002}), stop=1.0)
    assert r.error is None
    core = simulate(presets.get("arm-nominal-tight").with_(t_final=1.0, Ts=0.002))
    q = np.c_[r.signals["plant.q1"], r.signals["plant.q2"]][::2]
    # the plant is integrated over two 1 ms intervals instead of one 2 ms interval
    diff = np.abs(q - core["q"]).max()
    report("multirate: max |q_cosim - q_core(Ts = 2 ms)|", diff)
    assert diff < TOL
    tau = r.signals["controller.tau1"]
    assert np.array_equal(tau[1::2][:100], tau[0::2][:100])  # held over the odd points


def write_system(tmp_path, doc: dict) -> Path:
    p = tmp_path / "system.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def base_doc():
    return yaml.safe_load((SYSTEMS / "arm.yaml").read_text())


@pytest.mark.parametrize(
    "mutate, expected",
    [
        (lambda d: d.update(colour="red"), r"system.yaml:\d+: \(top level\): unknown key 'colour'"),
        (lambda d: d["components"]["plant"].update(fmu="Nope.fmu"), r"components.plant.fmu: FMU 'Nope.fmu' not found"),
        (lambda d: d["components"]["plant"].setdefault("parameters", {}).update(delta_m3=1.0),
         r"components.plant.parameters.delta_m3: TwoLinkArm.fmu has no variable 'delta_m3'"),
        (lambda d: d["components"]["controller"]["parameters"].update(observer=1.0),
         r"components.controller.parameters.observer: ArmController.fmu.observer is Boolean, got float"),
        (lambda d: d["connections"].append("reference.q_ref1 -> controller.q1"),
         r"connections\[12\]: input controller.q1 is already connected \(connections\[0\]\)"),
        (lambda d: d["connections"].append("plant.q1 -> reference.q_ref1"),
         r"connections\[12\]: reference.q_ref1 is output, expected input"),
        (lambda d: d["connections"].append("plant.q1 to controller.q1"),
         r"connections\[12\]: 'plant.q1 to controller.q1' is not a connection"),
        (lambda d: d["components"]["controller"].update(step=1.5), r"components.controller.step: expected integer"),
        (lambda d: d["components"]["controller"].update(step_size=0.0015),
         r"components.controller.step_size: 0.0015 s is not a multiple of the base step 0.001 s"),
        (lambda d: d["experiment"].update(stop=0.0), r"experiment.stop: stop \(0\) must be greater than start"),
        (lambda d: d["experiment"].update(step=-0.001), r"experiment.step: -0.001 is less than or equal to"),
        (lambda d: d["record"].append("controller.nothing"), r"record\[6\]: controller \(ArmController.fmu\) has no variable"),
    ],
)
def test_bad_system_files_get_one_line_each(tmp_path, mutate, expected):
    doc = base_doc()
    doc["fmu_dir"] = None
    del doc["fmu_dir"]
    mutate(doc)
    with pytest.raises(SystemFileError) as exc:
        load_system(write_system(tmp_path, doc))
    assert len(exc.value.errors) == 1, exc.value.errors
    import re

    assert re.search(expected, exc.value.errors[0]), exc.value.errors[0]


def test_cli_reports_bad_system_with_exit_2_and_writes_nothing(tmp_path, fmu_dir):
    doc = base_doc()
    doc["components"]["plant"]["parameters"] = {"delta_m3": 1.0}
    p = write_system(tmp_path, doc)
    out = tmp_path / "run.mcap"
    env = {"TAYLOR_NPC_FMU_DIR": str(fmu_dir), "PATH": "/usr/bin:/bin"}
    res = subprocess.run([sys.executable, "-m", "taylor_npc.cli", "simulate", str(p), "--out", str(out)],
                         capture_output=True, text=True, env=env)
    assert res.returncode == 2
    assert res.stderr.strip().count("\n") == 0 and "delta_m3" in res.stderr
    assert not out.exists()


def test_algebraic_loop_is_refused_naming_the_variables(tmp_path):
    doc = {
        "system": "loop",
        "experiment": {"stop": 0.01, "step": 0.001},
        "components": {"a": {"fmu": "UnicycleController.fmu"}, "b": {"fmu": "UnicycleController.fmu"}},
        "connections": ["a.v -> b.x", "b.v -> a.x"],
    }
    spec = load_system(write_system(tmp_path, doc))
    with pytest.raises(AlgebraicLoopError, match=r"a\.v -> b\.v -> a\.v|b\.v -> a\.v -> b\.v"):
        plan(spec, {n: describe_fmu(c.fmu) for n, c in spec.components.items()})


def test_no_loop_through_outputs_without_feedthrough(tmp_path):
    """plant -> controller -> plant is no loop: the plant's outputs do not depend on its inputs."""
    spec = load_system(SYSTEMS / "arm.yaml")
    pl = plan(spec, {n: describe_fmu(c.fmu) for n, c in spec.components.items()})
    assert set(pl.levels[0]) == {"plant", "reference"} and set(pl.levels[1]) == {"controller"}


def test_fmu_error_stops_the_run_and_keeps_the_record():
    """An invalid parameter is an fmi2Error already during initialisation (the FMU
    refuses to compute its initial outputs), so the run stops before the first row."""
    spec = load_system(SYSTEMS / "arm.yaml", {"controller.h": -1.0})
    r = run_system(spec)
    assert r.error is not None
    assert "controller (ArmController.fmu)" in r.error and "h must be" in r.error and "t = 0" in r.error
    assert "initialisation" in r.error
    assert len(r.t) == 0 and set(r.signals) >= {"plant.q1"}


def test_non_finite_value_stops_the_run_and_keeps_the_record(tmp_path):
    doc = base_doc()
    del doc["fmu_dir"]
    doc["components"]["nan"] = {"fmu": "NanSource.fmu", "parameters": {"t_nan": 0.005}}
    doc["record"].append("nan.y")
    r = run_system(load_system(write_system(tmp_path, doc)))
    assert r.error == "nan.y is not finite at t = 0.005"
    assert len(r.t) == 5 and np.all(r.signals["nan.y"] == 1.0)


def test_simulate_cli_writes_an_mcap_that_reads_back(tmp_path, fmu_dir):
    from taylor_npc.archive.runs import read_run

    out = tmp_path / "run.mcap"
    res = subprocess.run(
        [sys.executable, "-m", "taylor_npc.cli", "simulate", str(SYSTEMS / "arm.yaml"), "--out", str(out),
         "--stop", "0.2", "--set", "plant.delta_m2=5"],
        capture_output=True, text=True, env={"TAYLOR_NPC_FMU_DIR": str(fmu_dir), "PATH": "/usr/bin:/bin"})
    assert res.returncode == 0, res.stderr
    run = read_run(out)
    assert run.run["status"] == "ok" and run.run["parameters"] == {"plant.delta_m2": 5}
    direct = run_system(load_system(SYSTEMS / "arm.yaml", {"plant.delta_m2": 5.0}), stop=0.2)
    np.testing.assert_array_equal(run.signals["plant.q1"], direct.signals["plant.q1"])
    assert "arm.yaml" in run.attachments

"""The master's two engines and its instance reuse, on the real FMUs of the real build.

The compiled kernel (``cosim/kernel.c``) and the Python reference loop make the same FMI
calls with the same arguments in the same order, so on every shipped system, with both
twins, Gauss-Seidel and Jacobi, single-rate and multirate, they must record the same
values to the bit (``np.array_equal``, NaN equal to NaN), and fail the same way: the
same message and the same rows when an FMU returns fmi2Error or fmi2Discard mid-run
or an output turns NaN. Reusing instances through ``fmi2Reset`` must record what fresh
instances record, to the bit. Runs are kept short (50 ms of simulated time).
"""

import copy
import ctypes
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("fmpy")
from taylor_npc.cosim import kernel  # noqa: E402
from taylor_npc.cosim.master import InstanceCache, run_system  # noqa: E402
from taylor_npc.cosim.system import load_system  # noqa: E402
from taylor_npc.fmi.native import NATIVE_MODELS  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
SYSTEMS = ROOT / "studies" / "systems"
STOP = 0.05


def _has_native_twins(path: Path) -> bool:
    doc = yaml.safe_load(path.read_text())
    return all(Path(c["fmu"]).stem in NATIVE_MODELS for c in doc["components"].values())


#: (system file, twins) for every shipped system: its Python FMUs, and its native twins
#: where every component has one (NmpcController has none).
SHIPPED = [(p.name, twins) for p in sorted(SYSTEMS.glob("*.yaml"))
           for twins in ("python", "native") if twins == "python" or _has_native_twins(p)]


# One xdist worker runs this module: its module-scoped fixture is built once.
pytestmark = pytest.mark.xdist_group("engines")


@pytest.fixture(scope="module")
def fault_dir(tmp_path_factory, build_module):
    """The test-only FMUs NanSource and StepFault (light builds) in a folder of their own."""
    d = tmp_path_factory.mktemp("fault_fmus")
    build_module.build_fmu(ROOT / "tests" / "fmus" / "NanSource.py", d, light=True)
    build_module.build_fmu(Path(__file__).parent / "fmus" / "StepFault.py", d, light=True)
    return d


@pytest.fixture(autouse=True)
def _fmu_env(fmus, native_fmus, monkeypatch):
    monkeypatch.setenv("TAYLOR_NPC_FMU_DIR", str(next(iter(fmus.values())).parent))


def assert_same_record(a, b):
    assert a.error == b.error
    assert np.array_equal(a.t, b.t)
    assert list(a.signals) == list(b.signals)
    for name in a.signals:
        assert np.array_equal(a.signals[name], b.signals[name], equal_nan=True), name


def both_engines(spec, **kwargs):
    ref = run_system(spec, engine="reference", **kwargs)
    ker = run_system(spec, engine="kernel", **kwargs)
    assert ref.info["engine"] == "reference" and ker.info["engine"] == "kernel"
    return ref, ker


def multirate(spec):
    """The controller every second base step (its Ts set to match where it has one)."""
    from taylor_npc.cosim.master import describe

    ctrl = spec.components["controller"]
    changes = {"controller.Ts": 2 * spec.step} if "Ts" in describe(ctrl.fmu).variables else {}
    out = spec.with_parameters(changes)
    out.components["controller"].step = 2
    return out


@pytest.mark.parametrize("system, twins", SHIPPED)
@pytest.mark.parametrize("exchange", ["gauss-seidel", "jacobi"])
def test_engines_record_bitwise_the_same(system, twins, exchange):
    spec = load_system(SYSTEMS / system, fmus=twins)
    ref, ker = both_engines(spec, stop=STOP, exchange=exchange)
    assert ref.error is None and len(ref.t) == round(STOP / spec.step) + 1
    assert_same_record(ref, ker)
    assert ref.info["steps"] == ker.info["steps"] == len(ref.t) - 1
    # the run moved: the plant's first output is not constant over the 50 ms
    first = next(k for k in ref.signals if k.startswith("plant."))
    assert np.ptp(ref.signals[first]) > 0


@pytest.mark.parametrize("system, twins", SHIPPED)
def test_engines_agree_multirate_with_a_short_last_step(system, twins):
    """Controller at 2 ms on the 1 ms base step, and a stop time between two points
    (0.0515 s: the last step is 0.5 ms, and the controller is due there)."""
    spec = multirate(load_system(SYSTEMS / system, fmus=twins))
    ref, ker = both_engines(spec, stop=0.0515)
    assert ref.error is None and ref.t[-1] == 0.0515 and len(ref.t) == 53
    assert_same_record(ref, ker)
    tau = next(v for k, v in ref.signals.items() if k.startswith("controller."))
    assert np.array_equal(tau[1:50:2], tau[0:49:2])  # held over the odd points


def fault_system(fault_dir: Path, name: str, component: dict) -> Path:
    """ArmReference -> ``fault`` (a test-only FMU), 50 ms; ``fault.y`` recorded."""
    doc = {"system": "faults", "experiment": {"stop": STOP, "step": 0.001},
           "components": {"reference": {"fmu": "ArmReference.fmu"}, "fault": component},
           "connections": ["reference.q_ref1 -> fault.u"] if "StepFault" in component["fmu"]
           else [],
           "record": ["fault.y"]}
    path = fault_dir / f"{name}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


@pytest.mark.parametrize("discard, status", [(False, "ERROR"), (True, "DISCARD")])
def test_an_fmu_failing_mid_run_stops_both_engines_alike(fault_dir, discard, status):
    path = fault_system(fault_dir, f"step-fault-{discard}", {
        "fmu": "StepFault.fmu", "parameters": {"t_fail": 0.0105, "discard": discard}})
    ref, ker = both_engines(load_system(path))
    assert ref.error.startswith(f"fault (StepFault.fmu): fmi2DoStep returned {status} during "
                                "step at t = 0.01"), ref.error
    if not discard:  # the exception's text, logged by the FMU, ends the message
        assert ref.error.endswith("StepFault: failing at t = 0.01 as asked"), ref.error
    # rows 0..10 were recorded before the doStep from t = 0.01 failed
    assert len(ref.t) == 11 and ref.info["steps"] == ker.info["steps"] == 10
    assert_same_record(ref, ker)


def test_a_nan_output_stops_both_engines_alike(fault_dir):
    path = fault_system(fault_dir, "nan", {"fmu": "NanSource.fmu",
                                           "parameters": {"t_nan": 0.005}})
    ref, ker = both_engines(load_system(path))
    assert ref.error == "fault.y is not finite at t = 0.005"
    assert len(ref.t) == 5 and np.all(ref.signals["fault.y"] == 1.0)
    assert_same_record(ref, ker)


def test_an_initialisation_error_is_the_same_on_both_engines():
    spec = load_system(SYSTEMS / "arm.yaml", {"controller.h": -1.0}, fmus="native")
    ref, ker = both_engines(spec, stop=STOP)
    assert "controller (ArmController.fmu)" in ref.error and "initialisation" in ref.error
    assert_same_record(ref, ker)


def test_timing_measures_each_fmus_calls_and_changes_nothing_else():
    spec = load_system(SYSTEMS / "arm.yaml", fmus="native")
    plain = run_system(spec, stop=STOP)
    timed = run_system(spec, stop=STOP, timing=True)
    assert_same_record(plain, timed)
    assert "do_step_s" not in plain.info
    for key in ("do_step_s", "get_s", "set_s"):
        assert set(timed.info[key]) == {"reference", "controller", "plant"}
    # the plant integrates over every step, the reference only evaluates a closed form
    assert timed.info["do_step_s"]["plant"] > 0 and timed.info["set_s"]["reference"] == 0.0
    inside = sum(sum(timed.info[k].values()) for k in ("do_step_s", "get_s", "set_s"))
    assert 0 < inside < timed.info["wall_s"]
    assert timed.info["master_overhead_fraction"] == pytest.approx(
        1 - inside / timed.info["wall_s"])


#: Parameters of a first run, other than the system's own, that a reset instance must
#: forget: the plant's initial state and the controller's gains.
FIRST_RUN = {
    "arm.yaml": {"plant.q1_0": 0.4, "plant.delta_m2": 5.0, "controller.theta": 30.0},
    "arm-computed-torque.yaml": {"plant.q1_0": 0.4, "plant.delta_m2": 5.0},
    "arm-nmpc.yaml": {"plant.q1_0": 0.4, "plant.delta_m2": 5.0},
    "unicycle.yaml": {"plant.x_0": 0.5, "reference.v_ref": 2.0, "controller.Q_11": 2.0},
    "unicycle-kanayama.yaml": {"plant.x_0": 0.5, "reference.v_ref": 2.0, "controller.Kx": 2.0},
}


@pytest.mark.parametrize("system, twins", SHIPPED)
def test_reused_instances_record_what_fresh_ones_do(system, twins):
    assert set(FIRST_RUN) == {p.name for p in SYSTEMS.glob("*.yaml")}  # every shipped system
    first = load_system(SYSTEMS / system, FIRST_RUN[system], fmus=twins)
    second = load_system(SYSTEMS / system, fmus=twins)
    cache = InstanceCache()
    try:
        a = run_system(first, stop=STOP, instances=cache)
        b = run_system(second, stop=STOP, instances=cache)
        assert cache.created == 3 and cache.resets == 3  # the second run reset all three
    finally:
        cache.close()
    fresh_a = run_system(first, stop=STOP)
    fresh_b = run_system(second, stop=STOP)
    assert a.error is None and b.error is None
    assert_same_record(a, fresh_a)
    assert_same_record(b, fresh_b)
    # and the two runs differ, so the reset had something to forget
    assert not np.array_equal(fresh_a.signals["plant." + ("q1" if "arm" in system else "x")],
                              fresh_b.signals["plant." + ("q1" if "arm" in system else "x")])


@pytest.mark.parametrize("system, twins", SHIPPED)
def test_primed_instances_are_taken_as_they_are_and_record_what_fresh_ones_do(system, twins):
    """InstanceCache.prime (a study's worker, while its runner plans): the first run
    takes the primed instances without fmi2Reset, the next one resets them."""
    from taylor_npc.cosim.master import describe

    first = load_system(SYSTEMS / system, FIRST_RUN[system], fmus=twins)
    second = load_system(SYSTEMS / system, fmus=twins)
    cache = InstanceCache()
    try:
        for name, c in first.components.items():
            cache.prime(name, describe(c.fmu))
        assert cache.created == 3 and cache.resets == 0
        a = run_system(first, stop=STOP, instances=cache)
        assert cache.created == 3 and cache.resets == 0  # taken as primed
        b = run_system(second, stop=STOP, instances=cache)
        assert cache.created == 3 and cache.resets == 3
    finally:
        cache.close()
    assert a.error is None and b.error is None
    assert_same_record(a, run_system(first, stop=STOP))
    assert_same_record(b, run_system(second, stop=STOP))


@pytest.mark.parametrize("engine", ["kernel", "reference"])
def test_runs_of_the_same_instances_reuse_their_ports_and_loop_and_record_alike(engine):
    """The ports and kernel loop a cache keeps for its instances (InstanceCache.prepared)
    serve runs of other lengths and parameters, and record what fresh instances do."""
    first = load_system(SYSTEMS / "arm.yaml", FIRST_RUN["arm.yaml"], fmus="native")
    second = load_system(SYSTEMS / "arm.yaml", fmus="native")
    runs = [(first, STOP), (second, STOP / 2), (first, STOP + 0.0005), (second, STOP)]
    cache = InstanceCache()
    try:
        reused = [run_system(spec, stop=stop, engine=engine, instances=cache)
                  for spec, stop in runs]
        assert cache.created == 3 and cache.resets == 9
        (prepared,) = cache._prepared.values()  # one set of instances, one entry
        assert prepared.ports is not None
        assert (prepared.loop is not None) == (engine == "kernel")
    finally:
        cache.close()
    for (spec, stop), got in zip(runs, reused):
        assert got.error is None
        assert_same_record(got, run_system(spec, stop=stop, engine=engine))
    assert len(reused[1].t) == round(STOP / 2 / 0.001) + 1 and len(reused[2].t) == len(reused[3].t) + 1


def test_a_failed_run_frees_its_instances_instead_of_reusing_them(fault_dir):
    path = fault_system(fault_dir, "nan", {"fmu": "NanSource.fmu",
                                           "parameters": {"t_nan": 0.005}})
    spec = load_system(path)
    cache = InstanceCache()
    try:
        assert run_system(spec, instances=cache).error is not None
        assert cache.created == 2 and cache.resets == 0
        again = run_system(spec, instances=cache)
        assert cache.created == 4 and cache.resets == 0  # nothing was kept to reset
        assert again.error == "fault.y is not finite at t = 0.005"
        ok = run_system(spec, stop=0.004, instances=cache)
        assert ok.error is None
        run_system(spec, stop=0.004, instances=cache)
        assert cache.resets == 2  # the clean run's two instances were reset
    finally:
        cache.close()


# ---------------------------------------------------------------- kernel unavailable
def test_without_the_kernel_the_reference_engine_runs_with_one_note(tmp_path, monkeypatch, capsys):
    spec = load_system(SYSTEMS / "arm.yaml", fmus="native")
    with_kernel = run_system(spec, stop=STOP)
    assert with_kernel.info["engine"] == "kernel"
    monkeypatch.setenv(kernel.LIBRARY_ENV, str(tmp_path / "missing" / "_kernel.so"))
    capsys.readouterr()
    runs = [run_system(spec, stop=STOP) for _ in range(3)]
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("taylor-npc: note: cannot load the compiled "
                                                   "master loop"), err
    assert "the master runs its Python loop" in err
    for r in runs:
        assert r.info["engine"] == "reference"
        assert_same_record(r, with_kernel)
    with pytest.raises(kernel.KernelUnavailable, match="cannot load the compiled master loop"):
        run_system(spec, stop=STOP, engine="kernel")


def test_a_kernel_built_from_another_kernel_c_is_refused(tmp_path, monkeypatch):
    src = tmp_path / "old.c"
    src.write_text("int npc_kernel_abi(void) { return 0; }\nint npc_run(void *l, int k) "
                   "{ (void)l; return k; }\n")
    lib = tmp_path / "old.so"
    subprocess.run(["gcc", "-shared", "-fPIC", str(src), "-o", str(lib)], check=True)
    monkeypatch.setenv(kernel.LIBRARY_ENV, str(lib))
    with pytest.raises(kernel.KernelUnavailable, match=r"another kernel.c \(ABI 0, expected "):
        kernel.load()


def test_the_installed_package_has_the_kernel():
    """`make venv` (and `pip install .` with a compiler) builds it: no silent fallback here."""
    lib = kernel.load()
    assert isinstance(lib, ctypes.CDLL) and lib.npc_kernel_abi() == kernel.ABI


def test_the_simulate_command_says_once_when_the_kernel_is_missing(tmp_path, fmus):
    env = dict(os.environ, TAYLOR_NPC_FMU_DIR=str(next(iter(fmus.values())).parent),
               **{kernel.LIBRARY_ENV: str(tmp_path / "none.so")})
    out = tmp_path / "run.mcap"
    res = subprocess.run([sys.executable, "-m", "taylor_npc.cli", "simulate",
                          str(SYSTEMS / "arm.yaml"), "--fmus", "native", "--stop", "0.02",
                          "--out", str(out), "--quiet"], capture_output=True, text=True, env=env)
    assert res.returncode == 0, res.stderr
    assert res.stderr.count("note:") == 1 and "Python loop" in res.stderr
    assert out.is_file()


def test_unknown_engine_is_refused():
    spec = load_system(SYSTEMS / "arm.yaml", fmus="native")
    with pytest.raises(ValueError, match="engine must be one of 'auto', 'kernel', 'reference'"):
        run_system(copy.copy(spec), stop=STOP, engine="fast")

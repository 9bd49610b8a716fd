"""FMI 2.0 status semantics (issue 12, point 1): every illegal call order and every
refused value, in a C host (``tests/c_host/fmi2_calls_host.c``, compiled here) and through
fmpy, asserting the returned status, the one logged message and that the instance and
the host survive."""
import math
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from fmpy_tools import ERROR, OK, Instance

ROOT = Path(__file__).resolve().parents[2]
DT = 1e-3
OK_, ERR, FAT = 0, 3, 4


@pytest.fixture(scope="session")
def calls_host(tmp_path_factory):
    import fmpy
    headers = Path(fmpy.__file__).parent / "c-code"
    out = tmp_path_factory.mktemp("calls") / "calls_host"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", f"-I{headers}",
                    str(ROOT / "tests" / "c_host" / "fmi2_calls_host.c"), "-o", str(out), "-ldl"],
                   check=True, env={"PATH": "/usr/bin:/bin"})
    return out


@pytest.fixture(scope="session")
def arm(fmus, tmp_path_factory):
    """(fmu, extracted folder, {name: vr}) of ArmController."""
    fmu = fmus["ArmController"]
    where = tmp_path_factory.mktemp("arm_calls")
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(where)
    md = read_model_description(str(fmu))
    return fmu, where, {v.name: v.valueReference for v in md.modelVariables}, md.guid


@pytest.fixture(scope="session")
def fatal_fmu(build_module, tmp_path_factory, fmu_cache):
    return build_module.build_fmu(ROOT / "tests" / "fmus" / "FatalSlave.py",
                                  tmp_path_factory.mktemp("fatal"), cache=fmu_cache)


def run_calls(host, fmu_dir: Path, guid: str, identifier: str, calls):
    lib = fmu_dir / "binaries" / "linux64" / f"{identifier}.so"
    proc = subprocess.run([str(host), str(lib), (fmu_dir / "resources").as_uri(), guid, *calls],
                          capture_output=True, text=True, env={"PATH": "/usr/bin:/bin"},
                          timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr  # the host survives
    assert proc.stdout.rstrip().endswith("EXIT"), proc.stdout + proc.stderr
    results, logs, current = [], {}, None
    for line in proc.stdout.splitlines():
        if line.startswith("CALL "):
            fields = line.split()
            status = int(fields[2].split("=")[1])
            value = fields[3].split("=")[1] if len(fields) > 3 else None
            results.append((fields[1], status, value, logs.pop("pending", [])))
        elif line.startswith("LOG") and "status=0" not in line:
            logs.setdefault("pending", []).append(line)
    return results, proc.stderr


INIT = ["inst", "setup:0", "enter", "exit"]
STEPS5 = [f"step:{k * DT!r}:{DT!r}" for k in range(5)]

# (id, calls after which the last call is checked, expected status, message parts)
ORDER_CASES = [
    ("step-after-instantiate", ["inst", "step:0:0.001"], ERR,
     ["fmi2DoStep is not allowed in state instantiated"]),
    ("step-in-initialization-mode", ["inst", "setup:0", "enter", "step:0:0.001"], ERR,
     ["fmi2DoStep is not allowed in state initializationMode"]),
    ("step-after-terminate", INIT + ["term", "step:0:0.001"], ERR,
     ["fmi2DoStep is not allowed in state terminated"]),
    ("step-backwards", INIT + STEPS5 + ["step:0.001:0.001"], ERR,
     ["fmi2DoStep", "currentCommunicationPoint 0.001", "current time 0.005"]),
    ("step-jumping-ahead", INIT + STEPS5 + ["step:0.01:0.001"], ERR,
     ["currentCommunicationPoint 0.01", "current time 0.005"]),
    ("setup-after-initialization", INIT + ["setup:0"], ERR,
     ["fmi2SetupExperiment is not allowed in state stepComplete"]),
    ("enter-twice", ["inst", "setup:0", "enter", "enter"], ERR,
     ["fmi2EnterInitializationMode is not allowed in state initializationMode"]),
    ("exit-without-enter", ["inst", "setup:0", "exit"], ERR,
     ["fmi2ExitInitializationMode is not allowed in state instantiated"]),
    ("terminate-before-initialization", ["inst", "term"], ERR,
     ["fmi2Terminate is not allowed in state instantiated"]),
    ("get-before-initialization", ["inst", "getr:{tau1}"], ERR,
     ["fmi2GetReal is not allowed in state instantiated"]),
    ("set-after-terminate", INIT + ["term", "setr:{q1}:0.2"], ERR,
     ["fmi2SetReal is not allowed in state terminated"]),
    ("cancel-step", INIT + ["cancel"], ERR, ["fmi2CancelStep is not allowed in state stepComplete"]),
    ("deserialize-junk", INIT + ["deser-junk"], ERR,
     ["fmi2DeSerializeFMUstate", "not a state serialized by this FMU"]),
]


@pytest.mark.parametrize("case", ORDER_CASES, ids=[c[0] for c in ORDER_CASES])
def test_illegal_call_order_in_c_host(calls_host, arm, case):
    _, calls, expected, parts = case
    fmu, where, vr, guid = arm
    calls = [c.format(**vr) for c in calls]
    results, _ = run_calls(calls_host, where, guid, "ArmController", calls + ["free"])
    call, status, _, logs = results[-2]
    assert status == expected, results
    assert len(logs) == 1, logs
    assert all(p in logs[0] for p in parts), logs
    assert all(s == OK_ for _, s, _, _ in results[:-2]), results  # the legal calls passed


def test_instance_survives_an_illegal_call_and_steps_on(calls_host, arm):
    fmu, where, vr, guid = arm
    calls = INIT + ["step:0.003:0.001", "deser-junk", "step:0:0.001", "getr:%d" % vr["tau1"],
                    "free"]
    results, _ = run_calls(calls_host, where, guid, "ArmController", calls)
    assert [s for _, s, _, _ in results] == [OK_] * 4 + [ERR, ERR, OK_, OK_, OK_], results
    assert math.isfinite(float(results[-2][2]))


# (id, calls, index of the refused call, message parts, (getter call, expected value))
VALUE_CASES = [
    ("invalid-parameter-at-exit", ["inst", "setup:0", "enter", "setr:{h}:-1", "exit"],
     ["h must be a finite number > 0"], None),
    ("unknown-vr-setReal", INIT + ["setr:99999:1"], ["valueReference 99999 is not a variable"],
     None),
    ("unknown-vr-getReal", INIT + ["getr:99999"], ["valueReference 99999 is not a variable"],
     None),
    ("unknown-vr-setBoolean", INIT + ["setb:99999:1"], ["valueReference 99999"], None),
    ("output-setReal", INIT + ["setr:{tau1}:1"], ["tau1", "not a settable Real"],
     None),
    ("Real-as-Boolean", INIT + ["setb:{h}:1"], ["h (valueReference", "not a Boolean"], None),
    ("Boolean-as-Real", INIT + ["setr:{integral}:1"], ["integral", "not a settable Real"], None),
    ("integer-of-an-FMU-without", INIT + ["seti:{h}:1"], ["h (valueReference", "Integer"], None),
    ("fixed-Real-after-init", INIT + ["setr:{Ts}:0.5"], ["Ts is a fixed parameter"],
     ("getr:{Ts}", "0.001")),
    ("fixed-Boolean-after-init", INIT + ["setb:{integral}:1"],
     ["integral is a fixed parameter"], ("getb:{integral}", "0")),
    ("fixed-Boolean-observer-after-init", INIT + ["setb:{observer}:0"],
     ["observer is a fixed parameter"], ("getb:{observer}", "1")),
    ("tunable-refused-after-init", INIT + ["setr:{h}:-1"], ["h must be a finite number > 0"],
     ("getr:{h}", "0.01")),
    ("non-finite-input-at-step", INIT + ["setr:{q1}:nan", "step:0:0.001"],
     ["fmi2DoStep", "input q1 = nan is not finite"], None),
]


@pytest.mark.parametrize("case", VALUE_CASES, ids=[c[0] for c in VALUE_CASES])
def test_refused_value_in_c_host(calls_host, arm, case):
    """The refused call returns fmi2Error with one message naming the variable; the
    variable keeps its value, the torque does not change, the host goes on."""
    _, calls, parts, check = case
    fmu, where, vr, guid = arm
    calls = [c.format(**vr) for c in calls]
    compare_tau = calls[:4] == INIT and "step" not in calls[-1]
    tau = "getr:%d" % vr["tau1"]
    seq = calls[:-1] + ([tau] if compare_tau else []) + calls[-1:]
    seq += ([check[0].format(**vr)] if check else []) + ([tau] if compare_tau else [])
    results, _ = run_calls(calls_host, where, guid, "ArmController", seq + ["free"])
    index = len(calls) - 1 + (1 if compare_tau else 0)
    refused = results[index]
    assert refused[0] == calls[-1] and refused[1] == ERR, results
    assert len(refused[3]) == 1 and all(p in refused[3][0] for p in parts), refused
    assert all(r[1] == OK_ for r in results[:index] + results[index + 1:]), results
    if check:
        assert results[index + 1][2] == check[1], results
    if compare_tau:
        taus = [r[2] for r in results if r[0] == tau]
        assert len(taus) == 2 and taus[0] == taus[1], results


def test_invalid_parameter_can_be_corrected_and_initialisation_completed(calls_host, arm):
    fmu, where, vr, guid = arm
    calls = ["inst", "setup:0", "enter", f"setr:{vr['h']}:-1", "exit", f"setr:{vr['h']}:0.01",
             "exit", "step:0:0.001", "free"]
    results, _ = run_calls(calls_host, where, guid, "ArmController", calls)
    assert [s for _, s, _, _ in results] == [OK_, OK_, OK_, OK_, ERR, OK_, OK_, OK_, OK_]


def test_double_free_null_instance_and_calls_after_free_are_ignored(calls_host, arm):
    fmu, where, vr, guid = arm
    calls = INIT + ["free", "free", "step:0:0.001", f"getr:{vr['tau1']}", "null"]
    results, stderr = run_calls(calls_host, where, guid, "ArmController", calls)
    assert [s for _, s, _, _ in results][-3:] == [ERR, ERR, ERR], results
    assert "fmi2FreeInstance called twice: ignored" in stderr
    assert "fmi2DoStep called after fmi2FreeInstance: ignored" in stderr
    assert "NULL instance" in stderr


def test_fatal_is_final(calls_host, fatal_fmu, tmp_path):
    where = tmp_path / "fatal"
    with zipfile.ZipFile(fatal_fmu) as zf:
        zf.extractall(where)
    md = read_model_description(str(fatal_fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    calls = INIT + ["step:0:0.001", f"setr:{vr['u']}:1", "step:0.001:0.001",
                    f"setr:{vr['u']}:0", "step:0.001:0.001", f"getr:{vr['y']}", "getstate",
                    "term", "free", "free"]
    results, _ = run_calls(calls_host, where, md.guid, "FatalSlave", calls)
    statuses = [s for _, s, _, _ in results]
    assert statuses == [OK_] * 6 + [FAT] * 6 + [OK_, OK_], results
    assert "SystemExit: FatalSlave: u > 0" in results[6][3][0]
    assert "state fatal" in results[7][3][0]


def test_python_exception_is_an_error_not_fatal(calls_host, fatal_fmu, tmp_path, arm):
    """A Python exception (here the core's ParameterError) is fmi2Error and the instance
    goes on; only SystemExit/KeyboardInterrupt (test above) are fatal."""
    fmu, where, vr, guid = arm
    calls = INIT + [f"setr:{vr['q1']}:inf", "step:0:0.001", f"setr:{vr['q1']}:0.1",
                    "step:0:0.001", "free"]
    results, _ = run_calls(calls_host, where, guid, "ArmController", calls)
    assert [s for _, s, _, _ in results] == [OK_] * 5 + [ERR, OK_, OK_, OK_], results


# ------------------------------------------------------------------------ fmpy
def fmpy_status(function, *args):
    return Instance.call(function, *args)


def test_illegal_call_orders_through_fmpy(fmus):
    inst = Instance(fmus["ArmController"], "fmpy")
    n = len(inst.messages)
    assert fmpy_status(inst.slave.doStep, 0.0, DT) == ERROR
    assert "fmi2DoStep is not allowed in state instantiated" in inst.messages[n][2]
    inst.slave.setupExperiment(startTime=0.0)
    inst.slave.enterInitializationMode()
    assert fmpy_status(inst.slave.doStep, 0.0, DT) == ERROR
    assert "state initializationMode" in inst.messages[-1][2]
    inst.slave.exitInitializationMode()
    for k in range(5):
        assert fmpy_status(inst.slave.doStep, k * DT, DT) == OK
    assert fmpy_status(inst.slave.doStep, 0.001, DT) == ERROR
    assert "current time 0.005" in inst.messages[-1][2]
    assert fmpy_status(inst.slave.doStep, 0.005, DT) == OK  # survives
    assert fmpy_status(inst.slave.deSerializeFMUstate, bytes(range(200))) == ERROR
    assert "not a state serialized" in inst.messages[-1][2]
    inst.slave.terminate()
    assert fmpy_status(inst.slave.doStep, 0.006, DT) == ERROR
    assert "state terminated" in inst.messages[-1][2]
    slave = inst.slave
    slave.fmi2FreeInstance(slave.component)
    slave.fmi2FreeInstance(slave.component)  # ignored
    slave.freeLibrary()


def test_refused_values_through_fmpy(fmus):
    inst = Instance(fmus["ArmController"], "fmpy")
    inst.slave.setupExperiment(startTime=0.0)
    inst.slave.enterInitializationMode()
    inst.set(h=-1.0)
    assert fmpy_status(inst.slave.exitInitializationMode) == ERROR
    assert "h must be a finite number > 0" in inst.errors()[-1]
    inst.set(h=0.01)
    assert fmpy_status(inst.slave.exitInitializationMode) == OK
    inst.set(q1=0.1, q2=0.1, q_ref1=0.2)
    tau = inst.get(["tau1", "tau2"])
    for call, args, message in [
            (inst.slave.setReal, ([inst.vr("Ts")], [0.5]), "Ts is a fixed parameter"),
            (inst.slave.setBoolean, ([inst.vr("integral")], [True]), "integral is a fixed parameter"),
            (inst.slave.setBoolean, ([inst.vr("observer")], [False]), "observer is a fixed parameter"),
            (inst.slave.setReal, ([99999], [1.0]), "valueReference 99999 is not a variable"),
            (inst.slave.getReal, ([99999],), "valueReference 99999 is not a variable"),
            (inst.slave.setBoolean, ([inst.vr("h")], [True]), "not a Boolean"),
            (inst.slave.setReal, ([inst.vr("h"), inst.vr("tau1")], [0.5, 1.0]), "tau1"),
            (inst.slave.setReal, ([inst.vr("h")], [-1.0]), "h must be a finite number > 0")]:
        n = len(inst.messages)
        assert fmpy_status(call, *args) == ERROR, message
        assert len(inst.messages) == n + 1 and message in inst.messages[n][2], inst.messages[n:]
    assert inst.slave.getReal([inst.vr("Ts"), inst.vr("h")]) == [1e-3, 0.01]
    assert inst.slave.getBoolean([inst.vr("integral"), inst.vr("observer")]) == [False, True]
    assert inst.get(["tau1", "tau2"]) == tau  # 1712 N m stays 1712 N m
    assert inst.step(0.0, DT) == OK
    inst.free()


# ------------------------------------------------- one glue for both kinds (issue 23)
RANGE_RULE = "    if (isfinite(value) && !below && !above && !fraction)\n        return 0;"


def _extracted_copy(fmu: Path, where: Path) -> Path:
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(where)
    return where


def test_a_refusal_rule_changed_in_the_glue_changes_both_kinds_of_fmu(fmus, native_fmus,
                                                                     tmp_path):
    """The rule "a parameter stays inside its declared range" is written once, in
    native/src/fmi2.c: switched off in a copy of that file, the Python FMU (its export
    library compiled from the copy) and the native FMU (its sources/ compiled with the
    copy) both accept observer_substeps = 2000 (declared max 1000, which neither the core
    nor the C model checks), where the shipped ones refuse it with the same message."""
    from taylor_npc.fmi import runtime

    glue = tmp_path / "glue"
    shutil.copytree(ROOT / "native" / "src", glue)
    text = (glue / "fmi2.c").read_text()
    assert text.count(RANGE_RULE) == 1
    (glue / "fmi2.c").write_text(text.replace(RANGE_RULE, RANGE_RULE.replace(
        "if (", "if (1 || (").replace(")\n", "))\n")))
    python = _extracted_copy(fmus["ArmController"], tmp_path / "python")
    runtime.compile_export_library(python / "binaries" / "linux64" / "ArmController.so",
                                   glue=glue)
    native = _extracted_copy(native_fmus["ArmController"], tmp_path / "native")
    shutil.copy(glue / "fmi2.c", native / "sources" / "fmi2.c")
    sources = [str(native / "sources" / f) for f in ("fmi2.c", "npc_slave.c", "npc_core.c",
                                                     "ArmController.c")]
    subprocess.run(["gcc", "-std=c99", "-O1", "-fPIC", "-shared", *sources, "-o",
                    str(native / "binaries" / "linux64" / "ArmController.so"), "-lm"],
                   check=True)
    cases = [(fmus["ArmController"], None, False), (native_fmus["ArmController"], None, False),
             (fmus["ArmController"], python, True), (native_fmus["ArmController"], native, True)]
    refusals = []
    for fmu, unzipped, changed in cases:
        inst = Instance(fmu, "rule", unzip_dir=str(unzipped) if unzipped else None)
        status = inst.initialize(observer_substeps=2000.0)
        assert status == (OK if changed else ERROR), (fmu.parent.name, changed)
        if changed:
            assert inst.get(["observer_substeps"]) == [2000.0] and inst.step(0.0, DT) == OK
        else:
            refusals.append(inst.errors()[-1])
        inst.free()
    assert refusals == ["fmi2ExitInitializationMode: observer_substeps must be an integer "
                        ">= 0 and <= 1000, got 2000"] * 2


@pytest.mark.parametrize("kind", ["python", "native"])
def test_every_fmi_call_does_bounded_work(fmus, native_fmus, kind):
    """Issue 24, point 3: fmi2DoStep(0, 1e9) on ArmController (10^12 samples) is refused
    naming the declared limit, and so is observer_substeps = 1e9; the instance goes on."""
    inst = Instance((fmus if kind == "python" else native_fmus)["ArmController"], "bounded")
    assert inst.initialize(observer_substeps=1e9) == ERROR
    assert ("observer_substeps must be an integer >= 0 and <= 1000, got 1000000000"
            in inst.errors()[-1])
    inst.set(observer_substeps=0.0)
    assert fmpy_status(inst.slave.exitInitializationMode) == OK
    assert inst.step(0.0, 1e9) == ERROR
    assert ("communicationStepSize 1000000000 is 1000000000000 samples of Ts = 0.001, more "
            "than the 100000 one step may take (maxSamplesPerStep" in inst.errors()[-1])
    assert inst.step(0.0, 100.001) == ERROR  # just over 1e5 samples of 1 ms
    assert "step by at most 100 at a time" in inst.errors()[-1]
    assert inst.step(0.0, 2e-3) == OK  # two samples in one step
    inst.free()

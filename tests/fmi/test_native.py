"""The native C twins (issue 14): equal to the Python FMUs, built from their sources alone.

Parity
    Every shipped system co-simulated by the fmpy master with the Python FMUs and with
    their native twins (``fmus: native``), compared over the whole run.
Gains
    The closed forms in C (``native/src/npc_core.c``) against :mod:`taylor_npc.control.gains`.
Interface
    Same variables, attributes and model structure as the Python twin; fmpy's validator
    and ``fmutool -check`` find nothing.
Sources
    ``sources/`` alone compiled with ``gcc -std=c99 -Wall -Wextra -Werror -pedantic``
    and run; a closed loop in a C host under AddressSanitizer and UBSan.
FMI
    State machine, statuses and messages, FMU state and its serialisation, reset.
"""
from __future__ import annotations

import ctypes
import math
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fmpy")
from fmpy import read_model_description, simulate_fmu  # noqa: E402

from conftest import report  # noqa: E402
from fmpy_tools import ERROR, OK, Instance  # noqa: E402
from taylor_npc.fmi.native import NATIVE, NATIVE_MODELS  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
SYSTEMS = ROOT / "studies" / "systems"
PAPER_MISMATCH = {"plant.delta_m2": 5.0, "plant.delta_l2": 0.3, "plant.delta_I2": 1.0 / 6.0,
                  "plant.f_v": 10.0, "plant.f_c": 10.0}
STRICT = ["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]

#: (system, overrides, stop or None for the whole run): every shipped system with a twin,
#: with and without observer, integral action, mismatch and friction.
PARITY = [
    ("arm", {}, None),
    ("arm", {"controller.integral": True, **PAPER_MISMATCH}, None),
    ("arm", {"controller.observer": False}, 1.0),
    ("arm", {"controller.integral": True, "controller.printed_alpha": True,
             "controller.R_11": 1e-8, "controller.R_22": 1e-8}, 1.0),
    ("arm", {"controller.ping": True, "controller.R_11": 1e-8, "controller.R_22": 1e-8}, 1.0),
    ("arm", {"controller.tau_max1": 50.0, "controller.tau_max2": 20.0,
             "plant.f_v": 10.0, "plant.f_c": 10.0}, 1.0),
    ("arm-computed-torque", {}, None),
    ("arm-computed-torque", {"controller.integral": True, "controller.observer": False,
                             **PAPER_MISMATCH}, 1.0),
    ("unicycle", {}, None),
    ("unicycle", {"controller.wrap_angle": True, "controller.v_max": 20.0,
                  "controller.w_max": 30.0, "plant.d": 0.4}, 1.0),
    ("unicycle-kanayama", {}, None),
    ("unicycle-kanayama", {"controller.d": 0.5}, 1.0),
]
#: Shipped systems without a native twin, and why.
NO_TWIN = {"arm-nmpc": "NmpcController solves a nonlinear program on line with casadi; "
                       "it has no closed form to write in C"}
#: (positions and velocities: absolute, rad / m; inputs: relative to their max)
STATES = {"arm": ["plant.q1", "plant.q2", "plant.q_dot1", "plant.q_dot2"],
          "unicycle": ["plant.x", "plant.y", "plant.theta"]}
INPUTS = {"arm": ["controller.tau1", "controller.tau2"],
          "unicycle": ["controller.v", "controller.w"]}


def test_every_shipped_system_has_a_parity_case_or_a_reason():
    shipped = {p.stem for p in SYSTEMS.glob("*.yaml")}
    covered = {name for name, _, _ in PARITY}
    assert shipped == covered | set(NO_TWIN), shipped ^ (covered | set(NO_TWIN))
    assert not covered & set(NO_TWIN)


@pytest.mark.parametrize("system, overrides, stop", PARITY,
                         ids=[f"{s}-{i}" for i, (s, _, _) in enumerate(PARITY)])
def test_native_twins_equal_python_twins_in_the_master(system, overrides, stop, fmus,
                                                       native_fmus, monkeypatch):
    from taylor_npc.cosim.master import run_system
    from taylor_npc.cosim.system import load_system

    monkeypatch.setenv("TAYLOR_NPC_FMU_DIR", str(next(iter(fmus.values())).parent))
    runs = {}
    for twins in ("python", "native"):
        spec = load_system(SYSTEMS / f"{system}.yaml", overrides or None, fmus=twins)
        assert spec.fmus == twins
        assert all((c.fmu.parent.name == "native") == (twins == "native")
                   for c in spec.components.values())
        runs[twins] = run_system(spec, stop=stop)
        assert runs[twins].error is None, runs[twins].error
    py, nat = runs["python"], runs["native"]
    expected_rows = round(((stop or spec.stop) - spec.start) / spec.step) + 1
    assert len(py.t) == len(nat.t) == expected_rows
    np.testing.assert_array_equal(py.t, nat.t)
    kind = "arm" if system.startswith("arm") else "unicycle"
    d_state = max(np.max(np.abs(np.asarray(py.signals[k]) - np.asarray(nat.signals[k])))
                  for k in STATES[kind])
    d_input = max(np.max(np.abs(np.asarray(py.signals[k]) - np.asarray(nat.signals[k])))
                  / np.max(np.abs(py.signals[k])) for k in INPUTS[kind])
    moved = max(np.ptp(py.signals[k]) for k in STATES[kind])
    report(f"parity {system} {overrides} to {stop or spec.stop} s",
           f"max |d state| = {d_state:.2e}, max relative |d input| = {d_input:.2e}")
    assert moved > 1e-3  # the loop did something
    assert d_state <= 1e-9
    assert d_input <= 1e-9


@pytest.mark.parametrize("system", ["arm", "unicycle"])
def test_native_twins_in_libcosim_equal_python_twins_in_the_master(system, fmus, native_fmus,
                                                                   tmp_path, monkeypatch):
    """export-ssp of the native loop run by libcosim against the Python loop in the master
    with libcosim's ordering (Jacobi), over the whole run."""
    pytest.importorskip("libcosimpy")
    from taylor_npc.cosim.master import run_system
    from taylor_npc.cosim.ssp import export_ssp
    from taylor_npc.cosim.system import load_system

    monkeypatch.setenv("TAYLOR_NPC_FMU_DIR", str(next(iter(fmus.values())).parent))
    kind = "arm" if system.startswith("arm") else "unicycle"
    names = STATES[kind] + INPUTS[kind]
    native = load_system(SYSTEMS / f"{system}.yaml", fmus="native")
    ssp = export_ssp(native, tmp_path / f"{system}-native.ssp")
    out = tmp_path / "libcosim.npz"
    runner = ROOT / "tests" / "libcosim_runner.py"
    proc = subprocess.run([sys.executable, str(runner), str(ssp), repr(native.step),
                           repr(native.stop), str(out), *names],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    with np.load(out) as z:
        theirs = {k: z[k] for k in z.files}
    ours = run_system(load_system(SYSTEMS / f"{system}.yaml", fmus="python"), exchange="jacobi")
    assert ours.error is None
    assert len(theirs["t"]) == len(ours.t) - 1 == round(native.stop / native.step)
    d_state = max(np.max(np.abs(ours.signals[k][1:] - theirs[k])) for k in STATES[kind])
    d_input = max(np.max(np.abs(ours.signals[k][1:] - theirs[k])) / np.max(np.abs(ours.signals[k]))
                  for k in INPUTS[kind])
    report(f"libcosim native {system} vs master python (jacobi)",
           f"max |d state| = {d_state:.2e}, max relative |d input| = {d_input:.2e}")
    assert d_state <= 1e-9 and d_input <= 1e-9


# ------------------------------------------------------------------------ gains
@pytest.fixture(scope="module")
def core_lib(tmp_path_factory):
    """``npc_core.c`` as a shared library (with a stand-in for the glue's npc_fail)."""
    out = tmp_path_factory.mktemp("npc_core")
    stub = out / "stub.c"
    stub.write_text('#include "npc_status.h"\nint npc_fail(npc_instance *c, const char *f, '
                    '...) { (void)c; (void)f; return 1; }\n')
    lib = out / "libnpc_core.so"
    subprocess.run([*STRICT, "-O2", "-ffp-contract=off", "-fPIC", "-shared",
                    f"-I{NATIVE / 'src'}", str(NATIVE / "src" / "npc_core.c"), str(stub),
                    "-o", str(lib), "-lm"], check=True)
    return ctypes.CDLL(str(lib))


def _doubles(values):
    return (ctypes.c_double * len(values))(*values)


def _rel(native, core):
    native, core = np.asarray(native, float), np.asarray(core, float)
    scale = np.where(core == 0.0, 1.0, np.abs(core))
    return float(np.max(np.abs(native - core) / scale))


def test_arm_alphas_in_c_equal_the_core_for_random_h_and_weights(core_lib, rng):
    from taylor_npc.control.law_arm import arm_alphas

    worst = 0.0
    for _ in range(50):
        h = 10 ** rng.uniform(-3, -0.5)
        Q0, Q1, Q2 = (10 ** rng.uniform(-2, 6, size=2) for _ in range(3))
        for integral in (False, True):
            for printed in (False, True):
                for ping in (False, True):
                    out = (ctypes.c_double * 16)()
                    core_lib.npc_arm_alphas(ctypes.c_double(h), _doubles(Q1), _doubles(Q2),
                                            _doubles(Q0) if integral else None, printed, ping,
                                            out)
                    core = arm_alphas(h, np.diag(Q1), np.diag(Q2),
                                      np.diag(Q0) if integral else None,
                                      "printed" if printed else "exact",
                                      "ping" if ping else "horizon")
                    expected = np.array([core[f"alpha_{k}"].ravel() for k in range(4)])
                    worst = max(worst, _rel(np.array(out[:]).reshape(4, 4), expected))
    report("max relative difference of alpha_0..3 (C vs taylor_npc.control.gains)", f"{worst:.1e}")
    assert worst <= 1e-12


def test_unicycle_gains_in_c_equal_the_core(core_lib, rng):
    from taylor_npc.control.gains import general_gains

    worst = 0.0
    for _ in range(50):
        h = 10 ** rng.uniform(-3, -0.5)
        Q = 10 ** rng.uniform(-2, 6, size=3)
        K, G, V = (ctypes.c_double * 9)(), (ctypes.c_double * 9)(), (ctypes.c_double * 9)()
        core_lib.npc_unicycle_gains(ctypes.c_double(h), _doubles(Q), K, G, V)
        cK, cG, cV = general_gains(h, np.diag(Q), [1, 1, 1])
        worst = max(worst, _rel(K[:], cK.ravel()), _rel(G[:], cG.ravel()),
                    _rel(V[:], cV[0].ravel()))
    assert worst <= 1e-12


class _Observer(ctypes.Structure):
    _fields_ = [("L1", ctypes.c_double), ("L2", ctypes.c_double), ("substeps", ctypes.c_int),
                ("model", ctypes.c_double * 8)]


def test_observer_gain_in_c_is_the_solution_of_34(core_lib, rng):
    from taylor_npc.control.arm_model import ArmParameters
    from taylor_npc.control.observer import GauthierObserver, observer_gain

    class Params(ctypes.Structure):
        _fields_ = [(n, ctypes.c_double) for n in ArmParameters.names()]

    p = Params(*[getattr(ArmParameters(), n) for n in ArmParameters.names()])
    for theta in [*10 ** rng.uniform(-1, 3, size=20), 50.0]:
        Ts = 10 ** rng.uniform(-4, -2)
        o = _Observer()
        assert core_lib.npc_observer_init(None, ctypes.byref(o), ctypes.c_double(theta),
                                          ctypes.c_double(Ts), ctypes.byref(p)) == 0
        assert _rel([o.L1, o.L2], observer_gain(theta)) <= 1e-12
        assert o.substeps == GauthierObserver(ArmParameters(), theta).substeps(Ts)


def test_matrix_exponential_in_c_equals_scipy(core_lib, rng):
    from scipy.linalg import expm

    from taylor_npc.control.references import ArmReference

    A = ArmReference()._system()[0]
    for dt in (1e-3, 0.01, 0.1, 1.0, 3.0):
        out = (ctypes.c_double * 64)()
        core_lib.npc_expm(8, _doubles((A * dt).ravel()), out)
        E = expm(A * dt)
        assert np.max(np.abs(np.array(out[:]).reshape(8, 8) - E)) <= 1e-13 * np.max(np.abs(E))
    for _ in range(20):
        M = rng.normal(size=(8, 8)) * 10 ** rng.uniform(-3, 1)
        out = (ctypes.c_double * 64)()
        core_lib.npc_expm(8, _doubles(M.ravel()), out)
        E = expm(M)
        assert np.max(np.abs(np.array(out[:]).reshape(8, 8) - E)) <= 1e-12 * np.max(np.abs(E))


def test_native_arm_law_equals_the_core_for_random_h_q_r(native_fmus, rng):
    """One sample of the native ArmController against taylor_npc.control.law_arm.ArmLaw.torque."""
    from taylor_npc.control.arm_model import ArmParameters
    from taylor_npc.control.law_arm import ArmLaw

    worst = 0.0
    fmu = Instance(native_fmus["ArmController"], "law")
    for i in range(30):
        h = 10 ** rng.uniform(-3, -1)
        Q1, Q2, Q0 = (10 ** rng.uniform(0, 5, size=2) for _ in range(3))
        R = 10 ** rng.uniform(-12, -4, size=2)
        integral, printed, ping = (bool(b) for b in rng.integers(0, 2, size=3))
        x = rng.uniform(-1, 1, size=4)
        ref = rng.uniform(-1, 1, size=6)
        params = dict(h=h, Q1_11=Q1[0], Q1_22=Q1[1], Q2_11=Q2[0], Q2_22=Q2[1], Q0_11=Q0[0],
                      Q0_22=Q0[1], R_11=R[0], R_22=R[1], observer=False, integral=integral,
                      printed_alpha=printed, ping=ping)
        if i:
            fmu.slave.reset()
        assert fmu.initialize(**params) == OK
        fmu.set(q1=x[0], q2=x[1], q_dot1=x[2], q_dot2=x[3], q_ref1=ref[0], q_ref2=ref[1],
                q_dot_ref1=ref[2], q_dot_ref2=ref[3], q_ddot_ref1=ref[4], q_ddot_ref2=ref[5])
        tau = fmu.get(["tau1", "tau2"])
        law = ArmLaw(ArmParameters(), h, Q1, Q2, R, Q0 if integral else None,
                     "printed" if printed else "exact", "ping" if ping else "horizon")
        core = law.torque(x, ref[:2], ref[2:4], ref[4:], (0.0, 0.0) if integral else None)
        worst = max(worst, _rel(tau, core))
    fmu.free()
    report("max relative |d tau| of one sample, native vs ArmLaw, random h, Q, R", f"{worst:.1e}")
    assert worst <= 1e-12


# ---------------------------------------------------------------- interface
def _sources(path):
    """The ``<SourceFiles>`` of a model description."""
    md = read_model_description(str(path))
    return [f for config in md.buildConfigurations for files in config.sourceFileSets
            for f in files.sourceFiles]


def _variables(path):
    md = read_model_description(str(path))
    keys = ("name", "valueReference", "type", "causality", "variability", "initial", "start",
            "min", "max", "unit", "description", "declaredType")
    out = []
    for v in md.modelVariables:
        row = {k: getattr(v, k, None) for k in keys}
        row["declaredType"] = getattr(v.declaredType, "name", None)
        out.append(row)
    deps = [(u.variable.name, [d.name for d in (u.dependencies or [])]) for u in md.outputs]
    return md, out, deps


@pytest.mark.parametrize("name", NATIVE_MODELS)
def test_native_interface_is_the_python_twins(name, fmus, native_fmus):
    md_py, vars_py, deps_py = _variables(fmus[name])
    md_nat, vars_nat, deps_nat = _variables(native_fmus[name])
    assert vars_nat == vars_py
    assert deps_nat == deps_py
    ini_py = [(u.variable.name, [d.name for d in u.dependencies or []]) for u in md_py.initialUnknowns]
    assert [(u.variable.name, [d.name for d in u.dependencies or []])
            for u in md_nat.initialUnknowns] == ini_py
    assert (md_nat.defaultExperiment.stopTime, md_nat.defaultExperiment.stepSize) == \
        (md_py.defaultExperiment.stopTime, md_py.defaultExperiment.stepSize)
    cs = md_nat.coSimulation
    assert cs.modelIdentifier == name and not cs.needsExecutionTool
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    assert md_nat.guid != md_py.guid
    with zipfile.ZipFile(native_fmus[name]) as z:
        names = set(z.namelist())
    assert f"binaries/linux64/{name}.so" in names
    listed = _sources(native_fmus[name])
    assert f"{name}.c" in listed and {f"sources/{f}" for f in listed} <= names


def test_attributes_added_to_the_python_declaration_reach_the_native_fmu(tmp_path, monkeypatch):
    """min/max, a TypeDefinition and variability="discrete" added to the declaration (as the
    Python adapters may add them) appear in the native model description, which stays
    valid; an Integer parameter added there works, and the added ranges are enforced by
    the glue, generated from the declaration (test_declared_ranges_...)."""
    from xml.etree.ElementTree import Element, SubElement

    from taylor_npc.fmi import native

    original = native.declaration

    def declared(name):
        root = original(name)
        types = root.find("TypeDefinitions")
        if types is None:
            types = Element("TypeDefinitions")
            root.insert(list(root).index(root.find("LogCategories")), types)
        simple = SubElement(types, "SimpleType", name="Weight")
        SubElement(simple, "Real", min="1e-3", max="1e9")
        for sv in root.find("ModelVariables"):
            if sv.get("name") == "h":
                sv[0].set("min", "0.005")
                sv[0].set("max", "0.5")
            if sv.get("name") == "Q1_11":
                sv[0].set("declaredType", "Weight")
            if sv.get("name") == "tau1":
                sv.set("variability", "discrete")
        variables = root.find("ModelVariables")
        extra = SubElement(variables, "ScalarVariable", name="extra_count",
                           valueReference=str(len(variables)), causality="parameter",
                           variability="tunable")
        SubElement(extra, "Integer", start="3", min="0", max="9")
        return root

    monkeypatch.setattr(native, "declaration", declared)
    fmu, = native.build_native(["ArmController"], tmp_path)
    md = read_model_description(str(fmu), validate=True)
    v = {x.name: x for x in md.modelVariables}
    assert (float(v["h"].min), float(v["h"].max)) == (0.005, 0.5)
    assert v["Q1_11"].declaredType.name == "Weight" and v["tau1"].variability == "discrete"
    inst = Instance(fmu, "declared")
    assert inst.initialize(h=0.7) == ERROR  # the added max
    assert "h must be a finite number > 0.005 and <= 0.5, got 0.7" in _last_error(inst)
    inst.set(h=0.02, Q1_11=10.0)
    assert inst.call(inst.slave.exitInitializationMode) == OK and inst.step(0.0, 1e-3) == OK
    assert inst.call(inst.slave.setInteger, [inst.vr("extra_count")], [10]) == ERROR
    assert "extra_count must be an integer >= 0 and <= 9, got 10" in _last_error(inst)
    assert inst.slave.getInteger([inst.vr("extra_count")]) == [3]  # an Integer, too
    inst.slave.setInteger([inst.vr("extra_count")], [9])
    assert inst.slave.getInteger([inst.vr("extra_count")]) == [9]
    inst.free()


@pytest.mark.parametrize("name", NATIVE_MODELS)
def test_native_fmu_validates_with_fmpy_and_fmutool(name, native_fmus):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(native_fmus[name])) == []
    fmutool = Path(sys.executable).parent / "fmutool"
    proc = subprocess.run([str(fmutool), "-input", str(native_fmus[name]), "-check"],
                          capture_output=True, text=True)
    text = proc.stdout + proc.stderr
    assert proc.returncode == 0, text
    assert "compliant with FMI-2.0" in text and "No semantic error" in text, text
    assert "ERROR" not in text, text


# ----------------------------------------------------------------- sources
#: Inputs (start values) that make each FMU's outputs move in a standalone run.
SOURCE_RUN_INPUTS = {"ArmController": {"q1": 0.3}, "ComputedTorqueController": {"q1": 0.3},
                     "Unicycle": {"v": 1.0, "w": 0.5},
                     "UnicycleController": {"x": 1.0, "y": 0.5, "x_dot_ref": 2.0},
                     "KanayamaController": {"x": 1.0, "x_dot_ref": 2.0, "y": 0.5}}


@pytest.mark.parametrize("name", NATIVE_MODELS)
def test_sources_alone_build_strictly_and_run_as_the_shipped_binary(name, native_fmus, tmp_path):
    fmu = native_fmus[name]
    with zipfile.ZipFile(fmu) as z:
        z.extractall(tmp_path / "unzipped")
    sources = tmp_path / "sources"
    shutil.copytree(tmp_path / "unzipped" / "sources", sources)
    listed = _sources(fmu)
    lib = tmp_path / f"{name}.so"
    proc = subprocess.run([*STRICT, "-O2", "-fPIC", "-shared", "-fvisibility=hidden",
                                          *[str(sources / f) for f in listed], "-o", str(lib), "-lm"],
                          capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    rebuilt = tmp_path / "rebuilt"
    shutil.copytree(tmp_path / "unzipped", rebuilt)
    shutil.copy(lib, rebuilt / "binaries" / "linux64" / f"{name}.so")
    start = SOURCE_RUN_INPUTS.get(name, {})
    a = simulate_fmu(str(tmp_path / "unzipped"), stop_time=0.2, output_interval=1e-3,
                     start_values=start)
    b = simulate_fmu(str(rebuilt), stop_time=0.2, output_interval=1e-3, start_values=start)
    assert len(a) == len(b) == 201
    for field in a.dtype.names:
        np.testing.assert_allclose(b[field], a[field], rtol=1e-12, atol=1e-300)
    outputs = [v.name for v in read_model_description(str(fmu)).modelVariables
               if v.causality == "output"]
    if name in ("UnicycleController", "KanayamaController"):  # no memory: constant outputs
        assert all(a["v"] != 0.0) and all(a["w"] != 0.0)
    else:
        assert any(np.ptp(a[o]) > 0 for o in outputs)


def test_closed_loop_in_a_sanitized_c_host_reports_nothing(native_fmus, tmp_path):
    """ArmController + TwoLinkArm from sources/, and the host, built with ASan and UBSan."""
    import fmpy

    san = ["-fsanitize=address,undefined", "-fno-omit-frame-pointer", "-fno-sanitize-recover=all"]
    probe = tmp_path / "probe.c"
    probe.write_text("int main(void) { return 0; }\n")
    if subprocess.run(["gcc", *san, str(probe), "-o", str(tmp_path / "probe")],
                      capture_output=True).returncode != 0:
        pytest.skip("gcc cannot link -fsanitize=address,undefined here (libasan/libubsan missing)")
    libs, args = {}, []
    for name in ("ArmController", "TwoLinkArm"):
        with zipfile.ZipFile(native_fmus[name]) as z:
            z.extractall(tmp_path / name)
        src = tmp_path / name / "sources"
        listed = _sources(native_fmus[name])
        libs[name] = tmp_path / f"{name}_san.so"
        subprocess.run([*STRICT, "-g", "-O1", *san, "-fPIC", "-shared",
                        *[str(src / f) for f in listed], "-o", str(libs[name]), "-lm"], check=True)
    host = tmp_path / "loop_host"
    # the host is tests/c_host's (dlsym casts are not ISO C: no -pedantic for it)
    subprocess.run([*STRICT[:-1], "-g", *san, f"-I{Path(fmpy.__file__).parent / 'c-code'}",
                    str(ROOT / "tests" / "c_host" / "fmi2_loop_host.c"), "-o", str(host), "-ldl"],
                   check=True)
    ctl, arm = (read_model_description(str(native_fmus[n])) for n in ("ArmController", "TwoLinkArm"))
    vr = {n: {v.name: v.valueReference for v in md.modelVariables}
          for n, md in (("ctl", ctl), ("arm", arm))}
    y = ["q1", "q2", "q_dot1", "q_dot2"]
    nsteps, dt = 3000, 1e-3
    args = [str(libs["ArmController"]), (tmp_path / "ArmController").as_uri(), ctl.guid,
            str(libs["TwoLinkArm"]), (tmp_path / "TwoLinkArm").as_uri(), arm.guid,
            str(nsteps), repr(dt), *[str(vr["ctl"][n]) for n in y],
            str(vr["ctl"]["tau1"]), str(vr["ctl"]["tau2"]),
            str(vr["arm"]["tau1"]), str(vr["arm"]["tau2"]), *[str(vr["arm"][n]) for n in y]]
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:abort_on_error=0",
               UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1")
    env.pop("LD_PRELOAD", None)
    proc = subprocess.run([str(host), *args], capture_output=True, text=True, env=env, timeout=300)
    text = proc.stdout + proc.stderr
    assert proc.returncode == 0, text
    assert "FREED" in proc.stdout
    for alarm in ("AddressSanitizer", "LeakSanitizer", "runtime error", "LOG "):
        assert alarm not in text, text
    result = [float(v) for v in proc.stdout.split("RESULT")[1].split()[:6]]
    # The same loop through fmpy with the shipped binaries: the same numbers.
    c, a = Instance(native_fmus["ArmController"], "ctl"), Instance(native_fmus["TwoLinkArm"], "arm")
    assert c.initialize() == OK and a.initialize() == OK
    for k in range(nsteps):
        c.set(**dict(zip(y, a.get(y))))
        tau = c.get(["tau1", "tau2"])
        a.set(tau1=tau[0], tau2=tau[1])
        assert c.step(k * dt, dt) == OK and a.step(k * dt, dt) == OK
    expected = a.get(y) + tau
    c.free()
    a.free()
    np.testing.assert_allclose(result, expected, rtol=1e-9, atol=1e-12)
    assert all(map(math.isfinite, result)) and abs(result[0] - 0.1) > 1e-3  # it moved


#: What tests/c_host/fmi2_illegal_host.c's calls return on every native FMU: 0/1 for a
#: NULL/an instance from fmi2Instantiate, else the fmi2Status. "step-1e9" may complete on a
#: plant or a reference (bounded work); a sampled controller refuses it.
ILLEGAL = {
    **dict.fromkeys(["instantiate-null-name", "instantiate-empty-name",
                     "instantiate-model-exchange", "instantiate-wrong-guid",
                     "instantiate-null-guid"], 0),
    "instantiate-no-callbacks": 1, "instantiate": 1,
    **dict.fromkeys(["setup", "enter", "exit", "set-none-null", "freestate-null",
                     "freestate-null-state", "getstate", "getstate-again", "size", "serialize",
                     "deserialize", "setstate", "step", "freestate", "freestate-twice",
                     "freestate-last", "terminate", "reset", "freed-twice"], OK),
    **dict.fromkeys(["null-setup", "null-step", "null-get", "null-set", "null-getstate",
                     "null-reset", "quiet-illegal-step", "debug-logging-null-categories",
                     "debug-logging-unknown-category", "debug-logging-null-category",
                     "setup-nan-start", "setup-stop-before-start", "set-null-vr",
                     "set-null-values", "set-integer-unknown-vr", "get-null-vr",
                     "get-null-values", "get-vr-max", "get-boolean-of-a-real",
                     "status-null-value", "cancel", "step-nan-size", "step-nan-time",
                     "getstate-null", "setstate-null", "setstate-junk", "size-junk",
                     "size-null", "serialize-short-buffer", "serialize-null-buffer",
                     "deserialize-null", "deserialize-truncated", "deserialize-too-long",
                     "deserialize-null-state", "deserialize-bad-magic",
                     "deserialize-other-guid", "terminate-twice", "exit-after-reset",
                     "step-after-free", "get-after-free", "set-after-free",
                     "getstate-after-free", "reset-after-free", "terminate-after-free",
                     "logging-after-free"], ERROR),
}
SANITIZE = ["-fsanitize=address,undefined", "-fno-omit-frame-pointer",
            "-fno-sanitize-recover=all"]


@pytest.fixture(scope="module")
def illegal_host(tmp_path_factory):
    """tests/c_host/fmi2_illegal_host.c under ASan and UBSan (skips where gcc cannot)."""
    import fmpy

    where = tmp_path_factory.mktemp("illegal_host")
    probe = where / "probe.c"
    probe.write_text("int main(void) { return 0; }\n")
    if subprocess.run(["gcc", *SANITIZE, str(probe), "-o", str(where / "probe")],
                      capture_output=True).returncode != 0:
        pytest.skip("gcc cannot link -fsanitize=address,undefined here (libasan/libubsan missing)")
    host = where / "illegal_host"
    subprocess.run([*STRICT[:-1], "-g", *SANITIZE, f"-I{Path(fmpy.__file__).parent / 'c-code'}",
                    str(ROOT / "tests" / "c_host" / "fmi2_illegal_host.c"), "-o", str(host),
                    "-ldl", "-lm"], check=True)
    return host


@pytest.mark.parametrize("name", NATIVE_MODELS)
def test_every_illegal_call_order_in_a_sanitized_c_host(name, native_fmus, illegal_host,
                                                        tmp_path):
    """Issue 24, point 1: a second fmi2FreeInstance, every call after it, a NULL instance,
    NULL arrays and state pointers, damaged serialised states, a step of 1e9 s: each is
    refused (or done) without a byte of freed memory read, under ASan and UBSan, from
    sources/ built as the FMU ships them."""
    fmu = native_fmus[name]
    with zipfile.ZipFile(fmu) as z:
        z.extractall(tmp_path / name)
    src = tmp_path / name / "sources"
    lib = tmp_path / f"{name}_san.so"
    subprocess.run([*STRICT, "-g", "-O1", *SANITIZE, "-fPIC", "-shared",
                    *[str(src / f) for f in _sources(fmu)], "-o", str(lib), "-lm"], check=True)
    md = read_model_description(str(fmu))
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:abort_on_error=0",
               UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1")
    env.pop("LD_PRELOAD", None)
    proc = subprocess.run([str(illegal_host), str(lib), (tmp_path / name / "resources").as_uri(),
                           md.guid], capture_output=True, text=True, env=env, timeout=300)
    text = proc.stdout + proc.stderr
    assert proc.returncode == 0 and proc.stdout.rstrip().endswith("DONE"), text
    for alarm in ("AddressSanitizer", "LeakSanitizer", "runtime error"):
        assert alarm not in text, text
    got = dict(line.split()[1:] for line in proc.stdout.splitlines() if line.startswith("CASE"))
    sampled = any(v.name == "Ts" for v in md.modelVariables)
    assert int(got.pop("step-1e9")) in ((ERROR,) if sampled else (OK, ERROR))
    assert {k: int(v) for k, v in got.items()} == ILLEGAL
    assert "fmi2FreeInstance called twice: ignored" in proc.stderr
    assert "fmi2DoStep called after fmi2FreeInstance: ignored" in proc.stderr
    assert "quiet [logStatusError]: fmi2DoStep is not allowed in state instantiated" in \
        proc.stderr  # no logger: the message on stderr


def _violations(variable):
    """Values the declaration of ``variable`` (a taylor_npc.fmi.declaration.Variable)
    refuses: below its minimum, at an exclusive minimum, above its maximum, a fraction
    where it must be an integer."""
    lo, hi = variable.min, variable.max
    out = [] if lo is None else [lo - 1.0] + ([lo] if variable.min_exclusive else [])
    out += [] if hi is None else [hi + 1.0]
    return out + ([(lo or 0.0) + 0.5] if variable.integer else [])


@pytest.mark.parametrize("name", NATIVE_MODELS)
def test_declared_ranges_are_refused_by_both_twins_with_one_message(name, fmus, native_fmus):
    """Issue 24, point 2: every declared min/max (exclusive where declared so, integer
    where declared so) refused at fmi2ExitInitializationMode, with the same message from
    the Python twin and the native one, generated from the one declaration."""
    from taylor_npc.fmi.declaration import read_declaration

    twins = {kind: Instance(path, f"range-{kind}")
             for kind, path in (("python", fmus[name]), ("native", native_fmus[name]))}
    with zipfile.ZipFile(fmus[name]) as z:
        declared = read_declaration(z.read("modelDescription.xml"))
    ranged = [v for v in declared.variables
              if v.causality == "parameter" and v.type == "Real" and _violations(v)]
    assert ranged  # every model declares some
    checked = 0
    for v in ranged:
        for value in _violations(v):
            messages = {}
            for kind, inst in twins.items():
                inst.slave.reset()
                assert inst.initialize(**{v.name: value}) == ERROR, (kind, v.name, value)
                messages[kind] = _last_error(inst)
            assert messages["python"] == messages["native"], (v.name, value)
            assert messages["native"].startswith(f"fmi2ExitInitializationMode: {v.name} must be")
            checked += 1
    for inst in twins.values():
        inst.slave.reset()
        assert inst.initialize() == OK and inst.step(0.0, 1e-3) == OK  # the start values pass
        inst.free()
    report(f"{name}: declared bounds refused alike by both twins", checked)


def test_do_step_allocates_nothing(native_fmus, tmp_path):
    """The shipped binaries in a C host under a malloc counter: 10 or 2000 steps of the
    closed loop allocate the same number of times."""
    import fmpy

    counter = tmp_path / "count_alloc.so"
    subprocess.run(["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared",
                    str(ROOT / "tests" / "c_host" / "count_alloc.c"), "-o", str(counter)],
                   check=True)
    host = tmp_path / "loop_host"
    subprocess.run([*STRICT[:-1], f"-I{Path(fmpy.__file__).parent / 'c-code'}",
                    str(ROOT / "tests" / "c_host" / "fmi2_loop_host.c"), "-o", str(host), "-ldl"],
                   check=True)
    md, where = {}, {}
    for name in ("ArmController", "TwoLinkArm"):
        with zipfile.ZipFile(native_fmus[name]) as z:
            z.extractall(tmp_path / name)
        md[name] = read_model_description(str(native_fmus[name]))
        where[name] = tmp_path / name / "binaries" / "linux64" / f"{name}.so"
    vr = {n: {v.name: v.valueReference for v in m.modelVariables} for n, m in md.items()}
    y = ["q1", "q2", "q_dot1", "q_dot2"]

    def allocations(nsteps):
        args = [str(where["ArmController"]), (tmp_path / "ArmController").as_uri(),
                md["ArmController"].guid, str(where["TwoLinkArm"]),
                (tmp_path / "TwoLinkArm").as_uri(), md["TwoLinkArm"].guid, str(nsteps), "0.001",
                *[str(vr["ArmController"][n]) for n in y], str(vr["ArmController"]["tau1"]),
                str(vr["ArmController"]["tau2"]), str(vr["TwoLinkArm"]["tau1"]),
                str(vr["TwoLinkArm"]["tau2"]), *[str(vr["TwoLinkArm"][n]) for n in y]]
        proc = subprocess.run([str(host), *args], capture_output=True, text=True,
                              env=dict(os.environ, LD_PRELOAD=str(counter)))
        assert proc.returncode == 0 and "FREED" in proc.stdout, proc.stdout + proc.stderr
        return int(proc.stderr.split("ALLOC_CALLS")[1].split()[0])

    few, many = allocations(10), allocations(2000)
    report("malloc/calloc/realloc calls, closed loop of 10 and 2000 steps", f"{few}, {many}")
    assert few > 0  # the counter counts (the instances themselves are allocated)
    assert many == few


FUZZ = r"""
import math, sys
import numpy as np
sys.path.insert(0, sys.argv[3])
from fmpy_tools import Instance, OK, ERROR
rng = np.random.default_rng(int(sys.argv[2]))
fmu = Instance(sys.argv[1], "fuzz")
names = list(fmu.variables)
values = [0.0, 1.0, -1.0, 1e-3, 1e300, -1e300, math.nan, math.inf, -math.inf, 0.5, 50.0]
statuses = set()
state = None
t = 0.0
for _ in range(400):
    op = rng.integers(0, 12)
    name = names[rng.integers(0, len(names))]
    vr = int(rng.choice([fmu.vr(name), -1 % 2**32, 10**6]))
    value = float(rng.choice(values))
    if op == 0: s = fmu.call(fmu.slave.setReal, [vr], [value])
    elif op == 1: s = fmu.call(fmu.slave.getReal, [vr])
    elif op == 2: s = fmu.call(fmu.slave.setBoolean, [vr], [bool(rng.integers(0, 2))])
    elif op == 3: s = fmu.call(fmu.slave.getBoolean, [vr])
    elif op == 4:
        s = fmu.step(t, float(rng.choice([1e-3, 5e-4, 2e-3, 0.0, -1e-3, math.nan])))
        t += 1e-3
    elif op == 5: s = fmu.call(fmu.slave.setupExperiment, None, 0.0)
    elif op == 6: s = fmu.call(fmu.slave.enterInitializationMode)
    elif op == 7: s = fmu.call(fmu.slave.exitInitializationMode)
    elif op == 8: s = fmu.call(fmu.slave.reset); t = 0.0
    elif op == 9:
        try:
            state = fmu.slave.getFMUstate(); s = OK
        except Exception as exc:
            s = exc.status
    elif op == 10 and state is not None: s = fmu.call(fmu.slave.setFMUstate, state)
    elif op == 11: s = fmu.call(fmu.slave.terminate)
    else: s = OK
    statuses.add(int(s))
    assert s in (OK, ERROR), (op, s)
    if s == ERROR:
        assert fmu.errors() and fmu.errors()[-1].strip(), "an error without a message"
fmu.free()
print("STATUSES", sorted(statuses))
"""


@pytest.mark.parametrize("name", NATIVE_MODELS)
def test_random_fmi_call_sequences_never_crash_and_every_error_has_a_message(name, native_fmus):
    """400 random calls (bad value references, NaN, inf, illegal order, reset, state) in a
    subprocess, so that a crash fails this test and only this one."""
    for seed in (1, 2):
        proc = subprocess.run([sys.executable, "-c", FUZZ, str(native_fmus[name]), str(seed),
                               str(ROOT / "tests")], capture_output=True, text=True,
                              timeout=300)
        assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
        assert "STATUSES [0, 3]" in proc.stdout


# ---------------------------------------------------------------- FMI behaviour
def _last_error(instance):
    errors = instance.errors()
    return errors[-1] if errors else ""


def test_illegal_call_order_is_an_error_naming_the_call_and_state(native_fmus):
    fmu = Instance(native_fmus["ArmController"], "order")
    assert fmu.step(0.0, 1e-3) == ERROR
    assert "fmi2DoStep" in _last_error(fmu) and "instantiated" in _last_error(fmu)
    assert fmu.call(fmu.slave.exitInitializationMode) == ERROR
    assert "fmi2ExitInitializationMode" in _last_error(fmu)
    assert fmu.initialize() == OK
    assert fmu.call(fmu.slave.enterInitializationMode) == ERROR
    assert "stepComplete" in _last_error(fmu)
    fmu.free()


@pytest.mark.parametrize("what, action, named", [
    ("fixed parameter after initialisation", lambda f: f.set(Ts=2e-3), "Ts"),
    ("tunable parameter the law refuses", lambda f: f.set(h=-1.0), "h must be a finite number > 0"),
    ("tunable weight outside its range", lambda f: f.set(R_22=-1.0),
     "R_22 must be a finite number >= 0"),
    ("non-finite tunable parameter", lambda f: f.set(theta=math.nan),
     "theta must be a finite number > 0, got nan"),
    ("an output", lambda f: f.set(tau1=1.0), "tau1"),
    ("unknown value reference", lambda f: f.slave.setReal([999], [1.0]), "999"),
    ("Boolean through setReal", lambda f: f.slave.setReal([f.vr("observer")], [1.0]),
     "is not a Real variable"),
])
def test_bad_values_are_an_error_naming_the_variable(what, action, named, native_fmus):
    fmu = Instance(native_fmus["ArmController"], "bad")
    assert fmu.initialize() == OK
    real = [v for v in fmu.variables if fmu.variables[v].type == "Real"]
    before = fmu.get(real)
    assert fmu.call(action, fmu) == ERROR, what
    message = _last_error(fmu)
    assert named in message, message
    assert fmu.get(real) == before  # refused: nothing changed, as in the Python twins
    assert fmu.step(0.0, 1e-3) == OK  # and the instance goes on
    fmu.free()


def test_do_step_at_another_time_than_the_fmus_is_refused(native_fmus):
    fmu = Instance(native_fmus["TwoLinkArm"], "time")
    assert fmu.initialize() == OK
    assert fmu.step(0.0, 1e-3) == OK
    assert fmu.step(0.0, 1e-3) == ERROR  # backwards
    assert "is not the FMU's time 0.001" in _last_error(fmu)
    assert fmu.step(0.005, 1e-3) == ERROR  # a jump
    assert fmu.step(1e-3 + 1e-16, 1e-3) == OK  # a master's t += h rounding is absorbed
    fmu.free()


@pytest.mark.parametrize("name, parameter, value, words", [
    ("ArmController", "h", -1.0, "h must be a finite number > 0"),
    ("ArmController", "Q1_22", 0.0, "Q1_22 must be a finite number > 0, got 0"),
    ("ArmController", "tau_max1", -5.0, "tau_max1 must be a finite number >= 0, got -5"),
    ("ArmController", "theta", 1e12, "observer sub-steps per sample"),
    ("TwoLinkArm", "m1", -1.0, "m1 must be a finite number > 0"),
    ("TwoLinkArm", "delta_m2", -6.0, "m2 + delta_m2 must be > 0"),
    ("UnicycleController", "R_11", -1.0, "R_11 must be a finite number >= 0"),
    ("KanayamaController", "Kx", 0.0, "Kx must be a finite number > 0"),
    ("ArmReference", "w2", 0.0, "w2 must be a finite number > 0"),
    ("Unicycle", "rtol", 0.0, "rtol must be a finite number > 0"),
    ("ComputedTorqueController", "Kd_11", -1.0, "Kd_11 must be a finite number > 0"),
])
def test_a_bad_parameter_fails_initialisation_naming_it(name, parameter, value, words,
                                                        native_fmus):
    fmu = Instance(native_fmus[name], "param")
    start = float(fmu.variables[parameter].start)
    assert fmu.initialize(**{parameter: value}) == ERROR
    assert words in _last_error(fmu) and "fmi2ExitInitializationMode" in _last_error(fmu)
    fmu.set(**{parameter: start})  # still in initialisation mode: correct it, call again
    assert fmu.call(fmu.slave.exitInitializationMode) == OK and fmu.step(0.0, 1e-3) == OK
    fmu.slave.reset()
    assert fmu.initialize() == OK and fmu.step(0.0, 1e-3) == OK  # reset: start values again
    fmu.free()


def _run(fmu, t0, n, dt=1e-3, names=("tau1", "tau2", "q_hat1", "e0_1")):
    rows = []
    for k in range(n):
        fmu.set(q1=0.1 + 0.01 * math.sin(t0 + k * dt), q2=0.1, q_ref1=0.2, q_ref2=-0.1)
        rows.append(fmu.get(list(names)))
        assert fmu.step(t0 + k * dt, dt) == OK
    return rows


def test_fmu_state_get_set_and_serialisation_reproduce_the_run(native_fmus):
    fmu = Instance(native_fmus["ArmController"], "state")
    assert fmu.initialize(integral=True) == OK
    _run(fmu, 0.0, 50)
    state = fmu.slave.getFMUstate()
    blob = fmu.slave.serializeFMUstate(state)
    ahead = _run(fmu, 0.05, 50)
    fmu.slave.setFMUstate(state)
    assert _run(fmu, 0.05, 50) == ahead  # rolled back: the same values to the bit
    other = Instance(native_fmus["ArmController"], "other")
    assert other.initialize(integral=True) == OK
    restored = other.slave.deSerializeFMUstate(blob)
    other.slave.setFMUstate(restored)
    assert _run(other, 0.05, 50) == ahead
    broken = bytes(blob[:-1])
    assert other.call(other.slave.deSerializeFMUstate, broken) == ERROR
    assert "serialized state" in _last_error(other)
    for f, s in ((fmu, state), (other, restored)):
        f.slave.freeFMUstate(s)
        f.free()


def test_reset_gives_the_run_of_a_fresh_instance(native_fmus):
    fmu = Instance(native_fmus["ArmController"], "reset")
    assert fmu.initialize(integral=True) == OK
    first = _run(fmu, 0.0, 80)
    fmu.slave.reset()
    assert fmu.initialize(integral=True) == OK
    assert _run(fmu, 0.0, 80) == first
    fmu.free()


# ------------------------------------------------------ systems and studies
def test_one_key_of_a_system_file_selects_the_twins(fmus, native_fmus, tmp_path, monkeypatch):
    from taylor_npc.cosim.system import SystemFileError, load_system

    monkeypatch.setenv("TAYLOR_NPC_FMU_DIR", str(next(iter(fmus.values())).parent))
    text = (SYSTEMS / "arm.yaml").read_text()
    assert load_system(SYSTEMS / "arm.yaml").fmus == "python"  # the default
    native = tmp_path / "arm.yaml"
    native.write_text(text.replace("fmu_dir:", "fmus: native\nfmu_dir:"))
    spec = load_system(native)
    assert spec.fmus == "native"
    assert {c.fmu for c in spec.components.values()} == {
        native_fmus[n] for n in ("ArmReference", "ArmController", "TwoLinkArm")}
    assert load_system(native, fmus="python").fmus == "python"  # the argument wins
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("fmu_dir:", "fmus: c\nfmu_dir:"))
    with pytest.raises(SystemFileError) as err:
        load_system(bad)
    assert len(err.value.errors) == 1 and "fmus" in err.value.errors[0]
    assert err.value.errors[0].startswith(f"{bad}:")


def test_a_system_without_built_native_twins_says_how_to_build_them(fmus, tmp_path, monkeypatch):
    from taylor_npc.cosim.system import SystemFileError, load_system

    for name in ("ArmReference", "ArmController", "TwoLinkArm"):
        shutil.copy(fmus[name], tmp_path / f"{name}.fmu")
    monkeypatch.setenv("TAYLOR_NPC_FMU_DIR", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    system = tmp_path / "arm.yaml"
    system.write_text((SYSTEMS / "arm.yaml").read_text().replace("fmu_dir: ../../build/fmus\n", ""))
    assert load_system(system).fmus == "python"
    with pytest.raises(SystemFileError) as err:
        load_system(system, fmus="native")
    assert len(err.value.errors) == 3
    assert all("taylor-npc build-fmus --native" in line for line in err.value.errors)


def test_the_twins_study_runs_both_twins_on_the_same_cases(fmus, native_fmus, tmp_path,
                                                           monkeypatch):
    import yaml

    from taylor_npc.archive.runs import read_run
    from taylor_npc.studies.runner import plan_runs, run_study
    from taylor_npc.studies.schema import load_study

    monkeypatch.setenv("TAYLOR_NPC_FMU_DIR", str(next(iter(fmus.values())).parent))
    path = ROOT / "studies" / "native" / "arm-twins.yaml"
    plan = plan_runs(load_study(path))
    assert [r.labels["fmus"] for r in plan] == ["python", "native"] * 4
    doc = yaml.safe_load(path.read_text())
    doc["system"] = str(path.parent / doc["system"])
    doc["parameters"] = {"experiment.stop": 1.2}
    short = tmp_path / "twins.yaml"
    short.write_text(yaml.safe_dump(doc))
    res = run_study(load_study(short), tmp_path / "out", workers=1, stream=None)
    assert [r["status"] for r in res.runs] == ["ok"] * 8, [r["error"] for r in res.runs]
    for py, nat in zip(res.runs[::2], res.runs[1::2]):
        assert {k: v for k, v in py["parameters"].items() if k != "system.fmus"} == \
            {k: v for k, v in nat["parameters"].items() if k != "system.fmus"}
        for metric, value in py["metrics"].items():
            assert math.isfinite(value) and nat["metrics"][metric] == pytest.approx(value, rel=1e-9, abs=1e-12), metric
        ran = [read_run(tmp_path / "out" / r["file"]).metadata for r in (py, nat)]
        assert ['"fmus": "python"' in json_text(m) for m in ran] == [True, False]
        assert ['"fmus": "native"' in json_text(m) for m in ran] == [False, True]


def json_text(metadata) -> str:
    return " ".join(str(v) for section in metadata.values() for v in section.values())

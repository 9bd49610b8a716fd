"""The built FMUs as artifacts: validation, model structure, binaries, bundled core."""
import math
import re
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import pytest

pytest.importorskip("fmpy")
from fmpy.validation import validate_fmu  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
NAMES = ["ArmController", "UnicycleController", "ArmReference", "UnicycleReference",
         "TwoLinkArm", "Unicycle", "ComputedTorqueController", "KanayamaController",
         "NmpcController"]
CONTROLLERS = {"ArmController", "UnicycleController", "ComputedTorqueController",
               "KanayamaController", "NmpcController"}
PLANTS = {"TwoLinkArm", "Unicycle"}


def model_description(fmu: Path) -> ElementTree.Element:
    with zipfile.ZipFile(fmu) as zf:
        return ElementTree.fromstring(zf.read("modelDescription.xml"))


def test_every_product_fmu_is_built(fmus):
    assert sorted(fmus) == sorted(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_fmpy_validate_reports_no_problem(fmus, name):
    assert validate_fmu(str(fmus[name])) == []


@pytest.mark.parametrize("name", NAMES)
def test_fmutool_check_passes(fmus, name):
    fmutool = Path(sys.executable).parent / "fmutool"
    proc = subprocess.run([str(fmutool), "-input", str(fmus[name]), "-check"],
                          capture_output=True, text=True, timeout=120)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert "compliant with FMI-2.0" in out, out
    assert "No semantic error" in out, out
    assert "ERROR" not in out, out


def test_stock_pythonfmu_model_description_is_what_we_fix(tmp_path):
    """The reason for the post-processing: stock output has no InitialUnknowns."""
    from pythonfmu import FmuBuilder
    stock = FmuBuilder.build_FMU(ROOT / "benchmarks" / "FloorSlave.py", dest=tmp_path)
    problems = validate_fmu(str(stock))
    assert any("InitialUnknowns" in p for p in problems), problems


@pytest.mark.parametrize("name", NAMES)
def test_output_dependencies_and_initial_unknowns(fmus, name):
    root = model_description(fmus[name])
    variables = list(root.find("ModelVariables"))
    by_index = {i + 1: v for i, v in enumerate(variables)}
    inputs = {i for i, v in by_index.items() if v.get("causality") == "input"}
    outputs = {i for i, v in by_index.items() if v.get("causality") == "output"}
    parameters = {i for i, v in by_index.items() if v.get("causality") == "parameter"}
    structure = root.find("ModelStructure")
    listed = {int(u.get("index")): u.get("dependencies")
              for u in structure.find("Outputs")}
    assert set(listed) == outputs
    for index, deps in listed.items():
        assert deps is not None, "dependencies must be declared"
        declared = {int(d) for d in deps.split()}
        if name in CONTROLLERS:
            assert declared == inputs  # law (11)/(23)/(30): feedthrough from every input
        else:
            assert declared == set()  # plants and references: no direct feedthrough
    initial = {int(u.get("index")): {int(d) for d in u.get("dependencies").split()}
               for u in structure.find("InitialUnknowns")}
    assert set(initial) == outputs
    for deps in initial.values():
        assert deps == (parameters | inputs if name in CONTROLLERS else parameters)


@pytest.mark.parametrize("name", NAMES)
def test_state_capabilities_declared(fmus, name):
    cs = model_description(fmus[name]).find("CoSimulation")
    assert cs.get("canGetAndSetFMUstate") == "true"
    assert cs.get("canSerializeFMUstate") == "true"


@pytest.mark.parametrize("name", NAMES)
def test_binary_is_the_projects_export_library_with_its_runtime(fmus, name):
    """binaries/linux64 holds our export library (no libpython among its needed
    libraries) and the bundled libpython; resources/ the runtime description."""
    with zipfile.ZipFile(fmus[name]) as zf:
        names = set(zf.namelist())
        cfg = zf.read("resources/npc_fmu/runtime.cfg").decode()
    assert not [n for n in names if n.startswith("binaries/") and
                not n.startswith("binaries/linux64/")]
    libpython = "libpython%d.%d.so.1.0" % sys.version_info[:2]
    assert {f"binaries/linux64/{name}.so", f"binaries/linux64/{libpython}"} <= names
    assert "mode=bundled" in cfg and f"libpython=../binaries/linux64/{libpython}" in cfg
    assert "resources/npc_fmu/boot.py" in names


@pytest.mark.parametrize("name", NAMES)
def test_only_the_core_the_adapter_imports_is_bundled(fmus, name, build_module):
    """The adapter's static import closure, in one package named after its content:
    no report, study runner or CLI; the glue and the pythonfmu run-time classes."""
    with zipfile.ZipFile(fmus[name]) as zf:
        names = set(zf.namelist())
        cfg = zf.read("resources/npc_fmu/runtime.cfg").decode()
    package = next(line.split("=", 1)[1] for line in cfg.splitlines()
                   if line.startswith("package="))
    assert re.fullmatch(r"npc_fmu_[0-9a-f]{16}", package)
    prefix = f"resources/{package}/"
    bundled = {n[len(prefix):] for n in names if n.startswith(prefix) and n.endswith(".py")}
    assert {f"{name}.py", "npc_fmu_adapter.py", "pythonfmu/fmi2slave.py",
            "taylor_npc/__init__.py"} <= bundled
    # the adapter's import closure as grimp reads it (tests/import_oracle.py), no more,
    # no less: the build's walker is checked, not used, here
    import import_oracle

    scripts = [build_module.ADAPTERS[name], *build_module.support_files(name)]
    closure = sorted(import_oracle.closure_files(scripts))
    assert sorted(n[len("taylor_npc/"):] for n in bundled if n.startswith("taylor_npc/")) == closure
    assert "control/law_arm.py" in closure or name in ("ArmReference", "UnicycleReference")
    assert "pythonfmu/builder.py" not in bundled
    assert not [n for n in names if n.startswith("resources/taylor_npc/")]


# The paper's value of every tunable quantity, by FMU variable name (Section 3, Table 1).
PAPER_VALUES = {
    "ArmController": {"h": 0.01, "Q1_11": 2e2, "Q1_22": 2e2, "Q2_11": 2e2, "Q2_22": 2e2,
                      "R_11": 1e-8, "R_22": 1e-8, "Q0_11": 1e4, "Q0_22": 1e4, "m1": 10.0,
                      "m2": 5.0, "l1": 1.0, "l2": 1.0, "lc1": 0.5, "lc2": 0.5,
                      "I1": 10.0 / 12.0, "I2": 5.0 / 12.0, "q_hat0_1": 0.0, "q_dot_hat0_2": 0.0},
    "TwoLinkArm": {"m1": 10.0, "m2": 5.0, "l1": 1.0, "l2": 1.0, "lc1": 0.5, "lc2": 0.5,
                   "I1": 10.0 / 12.0, "I2": 5.0 / 12.0, "q1_0": 0.1, "q2_0": 0.1,
                   "q_dot1_0": 0.0, "q_dot2_0": 0.0},
    "ArmReference": {"amplitude": 1.5, "a": 5.0, "xi": 1.0, "w1": 10.0, "w2": 10.0},
    "UnicycleController": {"h": 0.01, "Q_11": 1e4, "Q_22": 1e4, "Q_33": 1e4, "R_11": 1e-7,
                           "R_22": 1e-7, "d": 0.5},
    "UnicycleReference": {"v_ref": 15.0, "w_ref": 4.0},
    "Unicycle": {"d": 0.5, "x_0": 0.0, "y_0": 4.0, "theta_0": -math.pi},
    # Peers: computed torque matched to law (11) at h = 0.01 s; Kanayama's published gains.
    "ComputedTorqueController": {"Kp_11": 10 / (3 * 0.01**2), "Kp_22": 10 / (3 * 0.01**2),
                                 "Kd_11": 5 / (2 * 0.01), "Kd_22": 5 / (2 * 0.01), "m1": 10.0,
                                 "m2": 5.0, "l1": 1.0, "lc1": 0.5, "lc2": 0.5,
                                 "I1": 10.0 / 12.0, "I2": 5.0 / 12.0, "q_hat0_1": 0.0},
    "KanayamaController": {"Kx": 10.0, "Ky": 64.0, "Ktheta": 16.0, "d": 0.0},
    "NmpcController": {"h": 0.01, "Q1_11": 2e2, "Q1_22": 2e2, "Q2_11": 2e2, "Q2_22": 2e2,
                       "m1": 10.0, "m2": 5.0, "l1": 1.0, "lc1": 0.5, "lc2": 0.5,
                       "I1": 10.0 / 12.0, "I2": 5.0 / 12.0, "q_hat0_1": 0.0},
}
UNITS = {"h": "s", "Ts": "s", "m1": "kg", "l1": "m", "I1": "kg.m2",
         "f_v": "N.m.s/rad", "tau1": "N.m", "q1": "rad", "q_dot1": "rad/s", "v_ref": "m/s"}


@pytest.mark.parametrize("name", NAMES)
def test_parameters_carry_paper_values_units_descriptions(fmus, name):
    variables = {v.get("name"): v for v in model_description(fmus[name]).find("ModelVariables")}
    for symbol, value in PAPER_VALUES[name].items():
        real = variables[symbol].find("Real")
        assert variables[symbol].get("causality") == "parameter"
        assert float(real.get("start")) == pytest.approx(value, rel=1e-15, abs=0.0), symbol
    for symbol, v in variables.items():
        assert v.get("description"), f"{symbol} has no description"
        if symbol in UNITS:
            assert v.find("Real").get("unit") == UNITS[symbol], symbol
    if "theta" in variables:  # observer gain of (34) in the arm; heading in the unicycle
        unit = "1/s" if name in ("ArmController", "ComputedTorqueController",
                                 "NmpcController") else "rad"
        assert variables["theta"].find("Real").get("unit") == unit

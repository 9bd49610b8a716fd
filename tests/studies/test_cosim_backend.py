"""Studies on the co-simulation master: FMU parameters as study parameters, same results as a direct run."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import report

pytest.importorskip("fmpy")
from taylor_npc.archive.runs import read_run  # noqa: E402
from taylor_npc.studies.backends import resolve_system  # noqa: E402
from taylor_npc.cosim.master import run_system  # noqa: E402
from taylor_npc.studies.runner import run_study  # noqa: E402
from taylor_npc.studies.schema import StudyError, load_study  # noqa: E402
from taylor_npc.cosim.system import load_system  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
ARM = ROOT / "studies" / "systems" / "arm.yaml"


@pytest.fixture(autouse=True)
def _fmu_env(fmus, monkeypatch):
    monkeypatch.setenv("TAYLOR_NPC_FMU_DIR", str(next(iter(fmus.values())).parent))


def system_copy(tmp_path, fmus) -> Path:
    """arm.yaml with fmu_dir pointing at the built FMUs: worker processes (forked before
    this test's environment was set) resolve the FMUs from the file alone."""
    doc = yaml.safe_load(ARM.read_text())
    doc["fmu_dir"] = str(next(iter(fmus.values())).parent)
    p = tmp_path / "arm.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def study_file(tmp_path, design, extra=None, system=ARM):
    doc = {
        "study": "cosim-test",
        "system": str(system),
        "parameters": {"experiment.stop": 0.3},
        "design": design,
        "metrics": {"e2_max": {"type": "max_error", "signals": ["plant.q2"], "references": ["reference.q_ref2"]}},
    }
    doc.update(extra or {})
    p = tmp_path / "study.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def test_system_parameters_are_the_fmu_parameters():
    system = resolve_system(str(ARM), ROOT)
    params = system.parameters()
    assert params["controller.theta"] == 50.0 and params["controller.R_11"] == 1e-12  # file value
    assert params["plant.delta_m2"] == 0.0 and params["controller.integral"] == 0.0
    assert system.groups()["payload"].parameters == ("plant.delta_m2", "plant.delta_l2", "plant.delta_I2")
    assert "plant.q1" in system.signal_names() and "controller.tau1" in system.signal_names()


def test_unknown_fmu_parameter_is_a_study_error(tmp_path):
    p = study_file(tmp_path, {"grid": {"controller.thetaa": [10, 20]}})
    with pytest.raises(StudyError, match="controller.thetaa"):
        load_study(p)


def test_a_run_converts_each_parameter_to_its_fmi_type_and_refuses_unknown_ones():
    from taylor_npc.common.records import RunFailure

    system = resolve_system(str(ARM), ROOT)
    params = {**system.parameters(), "experiment.stop": 0.01}
    convert = dict(system._converters(params))
    assert "experiment.stop" not in convert
    assert convert["controller.observer"] is bool and convert["controller.theta"] is float
    ints = [k for k, kind in system.parameter_types().items() if kind == "Integer"]
    assert all(convert[k] is int for k in ints)
    assert system._converters(params) is system._converters(dict(params))  # planned once
    res = system.run(params, 0)
    direct = run_system(load_system(ARM), stop=0.01)
    np.testing.assert_array_equal(res.signals["plant.q1"], direct.signals["plant.q1"])
    with pytest.raises(RunFailure, match="has no parameter 'controller.thetaa'"):
        system.run({**params, "controller.thetaa": 1.0}, 0)


def test_study_runs_equal_direct_cosimulation(tmp_path, fmus):
    p = study_file(tmp_path, {"product": [{"grid": {"payload": ["nominal", "paper"]}},
                                          {"grid": {"controller.integral": [0, 1]}}]},
                   system=system_copy(tmp_path, fmus))
    out = tmp_path / "out"
    run_study(load_study(p), out, workers=2)
    runs = list(out.glob("runs/*.mcap"))
    report("cosim study: runs archived", len(runs))
    assert len(runs) == 4
    for f in runs:
        run = read_run(f)
        params = run.run["parameters"]
        overrides = {k: v for k, v in params.items() if k.startswith(("plant.delta", "controller.integral"))}
        overrides = {k: (bool(v) if k == "controller.integral" else v) for k, v in overrides.items()}
        direct = run_system(load_system(ARM, overrides), stop=0.3)
        np.testing.assert_array_equal(run.signals["plant.q2"], direct.signals["plant.q2"])

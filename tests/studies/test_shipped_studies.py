"""Every study in studies/ validates against its co-simulated system, plans the runs it
describes, and validates unchanged on the core backend (same names)."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from taylor_npc.studies.runner import plan_runs
from taylor_npc.studies.schema import load_study

STUDIES = Path(__file__).resolve().parents[2] / "studies"
EXPECTED_RUNS = {
    "unicycle.yaml": 1,
    "arm-nominal-observer.yaml": 2,
    "arm-mismatch-integral.yaml": 8,
    "arm-sweep-h.yaml": 10,
    "arm-sweep-R.yaml": 9,
    "arm-sweep-theta.yaml": 9,
    "arm-sweep-payload.yaml": 12,
    "arm-integral-coefficients.yaml": 2,
    "unicycle-readings.yaml": 2,
    "arm-sensitivity.yaml": 12,
    "arm-pareto-R.yaml": 18,
    "arm-integral-convergence.yaml": 2,
}
CORE_TWIN = {"systems/arm.yaml": {"backend": "core", "preset": "arm-nominal-tight"},
             "systems/unicycle.yaml": {"backend": "core", "preset": "unicycle"}}


@pytest.fixture(autouse=True)
def _fmu_env(fmus, monkeypatch):
    monkeypatch.setenv("TAYLOR_NPC_FMU_DIR", str(next(iter(fmus.values())).parent))


def test_every_shipped_study_is_listed():
    assert sorted(p.name for p in STUDIES.glob("*.yaml")) == sorted(EXPECTED_RUNS)


@pytest.mark.parametrize("name", sorted(EXPECTED_RUNS))
def test_shipped_study_validates_on_cosim_and_core(name, tmp_path):
    s = load_study(STUDIES / name)
    assert s.system.identity()["backend"] == "cosim" and s.description
    plan = plan_runs(s)
    assert len(plan) == EXPECTED_RUNS[name]
    doc = yaml.safe_load((STUDIES / name).read_text())
    doc["system"] = CORE_TWIN[doc["system"]]
    twin = tmp_path / name
    twin.write_text(yaml.safe_dump(doc))
    core_plan = plan_runs(load_study(twin))
    assert [r.parameters for r in core_plan] == [r.parameters for r in plan]


def test_mismatch_study_covers_the_papers_cases():
    plan = plan_runs(load_study(STUDIES / "arm-mismatch-integral.yaml"))
    cases = {(r.labels["mismatch"], r.parameters["controller.integral"],
              r.parameters["controller.R_11"]) for r in plan}
    assert ("paper", 1.0, 1e-8) in cases and ("paper", 0.0, 1e-12) in cases
    paper = next(r for r in plan if r.labels["mismatch"] == "paper")
    assert (paper.parameters["plant.delta_m2"], paper.parameters["plant.f_v"],
            paper.parameters["plant.f_c"]) == (5.0, 10.0, 10.0)


def test_a_cosimulated_run_archives_its_fmus(tmp_path):
    import hashlib
    import json

    from taylor_npc.archive.runs import read_run
    from taylor_npc.studies.runner import run_study

    doc = yaml.safe_load((STUDIES / "arm-nominal-observer.yaml").read_text())
    doc["system"] = str(STUDIES / doc["system"])
    doc["parameters"] = {"experiment.stop": 0.05}
    # A window that starts after a 0.05 s run is refused at validation (issue 13).
    doc["metrics"] = {k: {kk: v for kk, v in m.items() if kk != "window"}
                      for k, m in doc["metrics"].items()}
    p = tmp_path / "short.yaml"
    p.write_text(yaml.safe_dump(doc))
    s = load_study(p)
    res = run_study(s, tmp_path / "out", workers=2, stream=None)
    assert [r["status"] for r in res.runs] == ["ok", "ok"], [r["error"] for r in res.runs]
    back = read_run(tmp_path / "out" / res.runs[1]["file"])
    fmus = s.system.fmus()
    assert set(fmus) == {"reference", "controller", "plant"}
    hashes = json.loads(back.metadata["provenance"]["fmu_sha256"])
    assert hashes == {n: hashlib.sha256(f.read_bytes()).hexdigest() for n, f in fmus.items()}
    for n in fmus:
        media, xml = back.attachments[f"{n}/modelDescription.xml"]
        assert media == "application/xml" and xml.startswith(b"<?xml")
    assert back.t[-1] == pytest.approx(0.05) and back.signals["controller.tau1"].size == 51

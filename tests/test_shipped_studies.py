"""Every study in studies/ validates against its system and plans the runs it describes."""

from __future__ import annotations

from pathlib import Path

import pytest

from taylor_npc.study import plan_runs
from taylor_npc.study_schema import load_study

STUDIES = Path(__file__).resolve().parent.parent / "studies"
EXPECTED_RUNS = {
    "unicycle.yaml": 1,
    "arm-nominal-observer.yaml": 2,
    "arm-mismatch-integral.yaml": 8,
    "arm-sweep-h.yaml": 10,
    "arm-sweep-R.yaml": 9,
    "arm-sweep-theta.yaml": 9,
    "arm-sweep-payload.yaml": 12,
}


def test_every_shipped_study_is_listed():
    assert sorted(p.name for p in STUDIES.glob("*.yaml")) == sorted(EXPECTED_RUNS)


@pytest.mark.parametrize("name", sorted(EXPECTED_RUNS))
def test_shipped_study_validates(name):
    s = load_study(STUDIES / name)
    plan = plan_runs(s)
    assert len(plan) == EXPECTED_RUNS[name]
    assert s.description


def test_mismatch_study_covers_the_papers_cases():
    plan = plan_runs(load_study(STUDIES / "arm-mismatch-integral.yaml"))
    cases = {(r.labels["mismatch"], r.parameters["integral"], r.parameters["R"]) for r in plan}
    assert ("paper", 1.0, 1e-8) in cases and ("paper", 0.0, 1e-12) in cases
    paper = next(r for r in plan if r.labels["mismatch"] == "paper")
    assert (paper.parameters["delta_m2"], paper.parameters["f_v"], paper.parameters["f_c"]) == (
        5.0, 10.0, 10.0)

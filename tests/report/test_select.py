"""Run selection by full identity (issue 19, point 3): the rules on hand-made indexes.

The report's own use of them, on a real archive, is in test_report.py and test_claims.py.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from taylor_npc.report.document import StudyIndex
from taylor_npc.report.select import (Need, SelectionError, select_all, select_one,
                                      twins_value)

SYSTEM = {"backend": "cosim", "system": "arm", "file": "arm.yaml", "text": "..."}
PY = {"plant": "a" * 64}


def _study(name: str, runs: list[tuple[str, dict, str]], hashes: dict | None = None,
           system: dict | None = None) -> StudyIndex:
    """A study index with ``runs`` = [(id, complete parameters, status)]."""
    manifest = {"study": name, "system": system or SYSTEM,
                "runs": [{"id": i, "status": s, "error": "boom" if s == "failed" else "",
                          "seed": 0, "file": f"runs/{i}.mcap", "labels": {}, "metrics": {}}
                         for i, _, s in runs]}
    return StudyIndex(Path(name), manifest, {i: dict(p) for i, p, _ in runs},
                      fmu_hashes={i: dict(hashes or PY) for i, _, _ in runs})


BASE = {"experiment.stop": 20.0, "controller.theta": 50.0, "system.fmus": 0.0}


def test_a_need_without_its_stop_time_is_refused():
    with pytest.raises(ValueError, match="experiment.stop"):
        Need({"controller.theta": 50.0})


def test_the_one_matching_run_is_chosen_and_the_stop_time_counts():
    short = _study("pareto", [("a" * 20, {**BASE, "experiment.stop": 3.0}, "ok")])
    long = _study("mismatch", [("b" * 20, BASE, "ok")])
    st, r = select_one([short, long], Need(BASE), "Fig. 8")
    assert (st.name, r["id"]) == ("mismatch", "b" * 20)


def test_no_match_names_the_need_and_the_failed_runs_that_match():
    st = _study("s", [("c" * 20, BASE, "failed")])
    with pytest.raises(SelectionError) as exc:
        select_one([st], Need(BASE), "Fig. 8")
    msg = str(exc.value)
    assert msg.startswith("Fig. 8: no ok run with experiment.stop = 20, controller.theta = 50")
    assert "s/cccccccccc (failed: boom)" in msg


def test_two_different_runs_are_ambiguous_and_the_message_says_how_they_differ():
    st = _study("s", [("d" * 20, BASE, "ok"),
                      ("e" * 20, {**BASE, "plant.coulomb_width": 1e-3}, "ok")])
    with pytest.raises(SelectionError) as exc:
        select_one([st], Need(BASE), "Fig. 8")
    msg = str(exc.value)
    assert "2 different runs" in msg and "dddddddddd" in msg and "eeeeeeeeee" in msg
    assert "plant.coulomb_width = 0.001" in msg and "no plant.coulomb_width" in msg
    # Naming the parameter settles it.
    assert select_one([st], Need({**BASE, "plant.coulomb_width": 1e-3}), "x")[1]["id"] == "e" * 20


def test_one_case_archived_in_two_studies_is_one_run():
    """Same system, FMUs, seed and parameters (to rounding: a logspace writes
    50.000000000000014 for 50): the copy of the first study is taken."""
    a = _study("arm-mismatch-integral", [("f" * 20, BASE, "ok")])
    b = _study("arm-sensitivity", [("g" * 20, {**BASE, "controller.theta": 50.000000000000014},
                                    "ok")])
    assert len(select_all([a, b], Need(BASE))) == 1
    assert select_one([a, b], Need(BASE), "x")[0].name == "arm-mismatch-integral"


@pytest.mark.parametrize("other", [{"hashes": {"plant": "b" * 64}},
                                   {"system": {**SYSTEM, "text": "other"}}])
def test_the_same_parameters_on_other_fmus_or_another_system_are_another_run(other):
    a = _study("a", [("h" * 20, BASE, "ok")])
    b = _study("b", [("i" * 20, BASE, "ok")], **other)
    with pytest.raises(SelectionError, match="other FMUs or system"):
        select_one([a, b], Need(BASE), "x")


def test_the_study_of_a_need_restricts_the_candidates():
    a = _study("a", [("j" * 20, BASE, "ok")])
    b = _study("b", [("k" * 20, {**BASE, "controller.theta": 25.0}, "ok")])
    assert select_one([a, b], Need({"experiment.stop": 20.0}, study="b"), "x")[1]["id"] == "k" * 20


def test_the_implementation_that_ran_fills_system_fmus():
    assert twins_value({}, {"fmus": "native"}) == 1.0
    assert twins_value({}, {"fmus": "python"}) == 0.0
    assert twins_value({}, {}) == 0.0  # the core backend runs the Python core
    assert twins_value({"system.fmus": 1.0}, {"fmus": "python"}) == 1.0

"""Planning a study computes each run's id with the system's part of the JSON written
once (issue 25: planning 10^5 runs spent most of its time re-encoding the system); the
ids are exactly those of :func:`taylor_npc.studies.plan.run_id`."""

from __future__ import annotations

import math

from study_helpers import write_study
from taylor_npc.studies.plan import _run_ids, fmu_hashes, plan_runs, run_id
from taylor_npc.studies.schema import load_study


def test_planned_ids_are_the_reference_ids(tmp_path):
    study = load_study(write_study(tmp_path, """\
        parameters: {r: 2}
        design:
          product:
            - grid: {k: {start: 0.5, stop: 3.0, num: 6}}
            - grid: {gains: [low, high], seed: [0, 4]}
        """))
    plan = plan_runs(study)
    assert len(plan) == 24 == len({r.id for r in plan})
    for r in plan:
        assert r.id == run_id(study.system.identity(), fmu_hashes(study), r.parameters, r.seed)


def test_the_fast_ids_agree_on_awkward_values():
    identity = {"backend": "core", "preset": {"z": "caf\u00e9", "a": [1, 2.5, (3, 4)],
                                              "n": None, "big": math.inf}}
    hashes = {"plant": "ab" * 32, "controller": "cd" * 32}
    rid = _run_ids(identity, hashes)
    for parameters, seed in [({"b": 1, "a": 2.5}, 0), ({"x": math.inf, "y": -0.0}, 7),
                             ({}, 3), ({"k": math.nan, "\u00e9": 1e-300}, 2**40)]:
        assert rid(parameters, seed) == run_id(identity, hashes, parameters, seed)

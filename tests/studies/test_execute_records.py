"""A run's record as the worker writes it: the fast encodings give the canonical text,
and a task split for the pool comes back whole (studies/execute.py, local_executor.py).
"""

from __future__ import annotations

import json
import math
import pickle
import random

import numpy as np
import pytest

from taylor_npc.common.records import canonical_json, jsonable
from taylor_npc.studies.execute import RunTask, _canonical, _FloatsText, _info
from taylor_npc.studies.local_executor import join_task, split_task
from taylor_npc.studies.plan import PlannedFmu, PlannedRun


@pytest.mark.parametrize("value", [
    {"b": 1.5, "a": 2, "c": "x", "d": 1e-05, "e": -0.0, "é": 5e-324},  # plain: the fast path
    {"a": math.nan, "b": 1.0},  # not JSON as it is: jsonable's strings
    {"a": math.inf}, {"a": -math.inf},
    {"a": np.float64(0.1), "b": np.int64(3)},  # numpy scalars
    {"a": True, "b": None},  # bools and None are not the plain kinds
    {"a": [1, 2], "b": (3, 4)}, {"a": {"x": 1}}, {1: 2.0}, {},
])
def test_the_record_encodings_are_the_canonical_ones(value):
    assert _canonical(value) == canonical_json(value)
    assert _info(value) == json.dumps(jsonable(value), sort_keys=True, default=str)


def test_a_task_split_for_the_pool_comes_back_whole():
    fmus = {"plant": PlannedFmu("/x/TwoLinkArm.fmu", "ab" * 32, 1234, 5678)}
    run = PlannedRun("0123456789abcdef0123", {"plant.m": 1.5, "experiment.stop": 0.2},
                     {"plant.m": 1.5}, {"payload": "paper"}, 7, fmus)
    attachments = {"s.yaml": ("application/yaml", b"study: s\n")}
    task = RunTask(run, "systems/arm.yaml", "/base", {"e": {"type": "rms_error"}},
                   "/out/runs/0123456789abcdef0123.mcap", {"name": "s"},
                   {"fmu_sha256": "{}"}, attachments)
    parts, rest = split_task(task)
    # the shared parts are the task's own objects (sent once per worker, by identity)
    assert any(p is attachments for p in parts) and any(p is fmus for p in parts)
    assert any(p is task.provenance for p in parts)
    back = join_task(pickle.loads(pickle.dumps(rest)), pickle.loads(pickle.dumps(parts)))
    assert back == task
    assert "study: s" not in repr(rest)  # no attachment travels with every task


def test_parameters_text_is_the_json_modules_run_after_run():
    """execute._FloatsText (a run's sixty parameters, few changing from run to run)
    writes what json.dumps(sort_keys=True) writes, whatever changes between two calls:
    values, zeros of either sign, the order of the keys; and declines (None) whatever it
    does not write itself (a non-float, a non-finite value)."""
    text = _FloatsText()
    rng = random.Random(7)
    keys = [f"c{i}.p{rng.randint(0, 99)}" for i in range(60)] + ["a", "Z", "é", 'q"x']
    base = {k: rng.uniform(-10, 10) for k in keys}
    specials = [0.0, -0.0, 5e-324, 1e16, 1.0, 2, True, math.nan, math.inf]
    written = declined = 0
    for _ in range(2000):
        d = dict(base)
        for k in rng.sample(keys, 3):
            d[k] = rng.choice(specials) if rng.random() < 0.3 else rng.uniform(-1, 1)
        if rng.random() < 0.05:
            d = {k: d[k] for k in reversed(list(d))}
        got = text(d)
        plain = all(type(v) is float and math.isfinite(v) for v in d.values())
        if got is None:
            declined += 1
            assert not plain
        else:
            written += 1
            assert got == json.dumps(d, sort_keys=True, separators=(",", ":"), allow_nan=False)
    assert written > 1000 and declined > 100

"""The planner writes a run's parameter JSON from fragments of the values every run
shares and the few its case sets (studies/plan.py _Fragments); the ids must be exactly
those of :func:`taylor_npc.studies.plan.run_id` whatever the values."""

from __future__ import annotations

import math

import pytest

from taylor_npc.studies.plan import _Fragments, _run_ids, run_id

IDENTITY = {"backend": "core", "preset": {"z": "caf\u00e9", "a": [1, 2.5], "n": None}}
HASHES = {"plant": "ab" * 32}


@pytest.mark.parametrize("base, varying", [
    ({"b": 1, "a": 2.5, "\u00e9\"q": 3}, {"a": 0.1}),       # ints, quotes, non-ASCII keys
    ({"x": 1.0, "y": 2.0}, {"y": -0.0, "x": 1e-300}),
    ({"x": 1.0}, {"new": 4.0}),                              # a key not in base
    ({"x": 1.0}, {"x": math.inf}),                           # JSON has no infinity
    ({"x": math.nan, "y": 1.0}, {"y": 2.0}),                 # nor NaN, in base either
    ({"x": 1.0, "y": 2.0}, {}),
    ({}, {"k": 5}),
])
def test_fragment_ids_are_the_reference_ids(base, varying):
    rid = _run_ids(IDENTITY, HASHES, base)
    full = {**base, **varying}
    for seed in (0, 7, 2**40):
        assert rid(full, seed, varying) == run_id(IDENTITY, HASHES, full, seed)


def test_fragments_decline_what_they_cannot_write():
    assert _Fragments({"x": 1.0}).body({"y": 1.0}) is None
    assert _Fragments({"x": 1.0}).body({"x": math.nan}) is None
    assert _Fragments({"x": math.inf}).body({}) is None
    assert _Fragments({"b": 2, "a": 1.5}).body({"b": 3}) == '{"a":1.5,"b":3.0}'

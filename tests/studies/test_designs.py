"""Designs: grid, zip, list, samplers and products expand as documented."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import qmc

from taylor_npc.studies.backends import Group
from taylor_npc.studies.designs import design_size, expand_design, range_values

GROUPS = {"payload": Group(("dm", "dl", "dI"), {"nominal": (0, 0, 0), "paper": (5, 0.3, 1 / 6)})}


def params(cases):
    return [dict(c.parameters) for c in cases]


def test_ranges():
    assert range_values([1, 2]) == [1, 2]
    assert range_values(3.5) == [3.5]
    assert range_values({"start": 0.005, "stop": 0.02, "step": 0.005}) == pytest.approx(
        [0.005, 0.01, 0.015, 0.02])
    assert range_values({"start": 1e-12, "stop": 1e-8, "num": 5, "scale": "log"}) == pytest.approx(
        [1e-12, 1e-11, 1e-10, 1e-9, 1e-8])
    assert range_values({"start": 0, "stop": 1, "num": 3}) == [0.0, 0.5, 1.0]


def test_grid_is_full_factorial_first_key_slowest():
    cases = expand_design({"grid": {"a": [1, 2], "b": [10, 20, 30]}}, {})
    assert params(cases) == [{"a": a, "b": b} for a in (1, 2) for b in (10, 20, 30)]


def test_zip_list_and_product():
    z = expand_design({"zip": {"a": [1, 2], "b": [3, 4]}}, {})
    assert params(z) == [{"a": 1, "b": 3}, {"a": 2, "b": 4}]
    lst = expand_design({"list": [{"a": 1}, {"a": 2, "seed": 7}]}, {})
    assert params(lst) == [{"a": 1}, {"a": 2}] and [c.seed for c in lst] == [None, 7]
    prod = expand_design({"product": [{"grid": {"payload": ["nominal", "paper"]}},
                                      {"list": [{"i": 0}, {"i": 1}]},
                                      {"grid": {"h": [0.01, 0.02]}}]}, GROUPS)
    assert len(prod) == 8
    assert prod[-1].parameters == {"dm": 5, "dl": 0.3, "dI": 1 / 6, "i": 1, "h": 0.02}
    assert prod[-1].labels == {"payload": "paper", "i": 1.0, "h": 0.02}


def test_group_by_explicit_values():
    (c,) = expand_design({"grid": {"payload": [[1, 2, 3]]}}, GROUPS)
    assert c.parameters == {"dm": 1, "dl": 2, "dI": 3} and c.labels == {"payload": "[1, 2, 3]"}


@pytest.mark.parametrize("kind", ["random", "lhs", "sobol"])
def test_samplers_are_seeded_and_in_bounds(kind):
    body = {"n": 16, "seed": 5, "parameters": {"a": {"low": -1, "high": 3},
                                               "b": {"low": 1e-6, "high": 1e-2, "scale": "log"}}}
    c1 = params(expand_design({kind: body}, {}))
    c2 = params(expand_design({kind: body}, {}))
    c3 = params(expand_design({kind: {**body, "seed": 6}}, {}))
    assert c1 == c2 and c1 != c3 and len(c1) == 16
    a = np.array([c["a"] for c in c1])
    b = np.array([c["b"] for c in c1])
    assert ((a >= -1) & (a <= 3)).all() and ((b >= 1e-6) & (b <= 1e-2)).all()


def test_latin_hypercube_has_one_sample_per_stratum():
    n = 10
    cases = expand_design({"lhs": {"n": n, "seed": 1, "parameters": {
        "a": {"low": 0, "high": 1}, "b": {"low": 0, "high": 10}}}}, {})
    for p, hi in (("a", 1), ("b", 10)):
        strata = sorted(int(c.parameters[p] / hi * n) for c in cases)
        assert strata == list(range(n))


def test_sobol_is_scipys_sequence():
    cases = expand_design({"sobol": {"n": 8, "seed": 2, "parameters": {
        "a": {"low": 0, "high": 1}, "b": {"low": 0, "high": 1}}}}, {})
    try:
        ref = qmc.Sobol(2, scramble=True, rng=2).random(8)
    except TypeError:  # scipy < 1.15
        ref = qmc.Sobol(2, scramble=True, seed=2).random(8)
    assert np.array([[c.parameters["a"], c.parameters["b"]] for c in cases]) == pytest.approx(ref)


def test_sampler_seed_defaults_to_study_seed():
    body = {"n": 4, "parameters": {"a": {"low": 0, "high": 1}}}
    assert params(expand_design({"random": body}, {}, seed=9)) == params(
        expand_design({"random": {**body, "seed": 9}}, {}))


_axes = st.dictionaries(st.sampled_from(["a", "b", "c", "d"]),
                        st.lists(st.integers(-5, 5), min_size=1, max_size=4, unique=True),
                        min_size=1, max_size=4)


@settings(max_examples=60, deadline=None)
@given(_axes)
def test_grid_is_the_cartesian_product(axes):
    cases = params(expand_design({"grid": axes}, {}))
    n = 1
    for v in axes.values():
        n *= len(v)
    assert len(cases) == n
    assert len({tuple(sorted(c.items())) for c in cases}) == n
    # A product of one-key grids is the same design.
    prod = params(expand_design({"product": [{"grid": {k: v}} for k, v in axes.items()]}, {}))
    assert prod == cases


def test_the_study_runner_does_not_import_scipy_stats_until_a_design_samples():
    """scipy.stats takes most of a second to import: the runner, the schema and the CLI
    load without it; a Latin hypercube design imports it when it is expanded."""
    import subprocess
    import sys

    code = ("import sys\n"
            "import taylor_npc.cli.run, taylor_npc.studies.runner, taylor_npc.studies.schema\n"
            "print('scipy.stats' in sys.modules)\n"
            "from taylor_npc.studies.designs import expand_design\n"
            "expand_design({'lhs': {'n': 2, 'parameters': {'a': {'low': 0, 'high': 1}}}}, {})\n"
            "print('scipy.stats' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "True"], out.stderr


SIZED = [
    {"grid": {"a": [1, 2], "b": {"start": 0, "stop": 1, "num": 5}}},
    {"grid": {}},
    {"zip": {"a": [1, 2, 3], "b": [4, 5, 6]}},
    {"list": [{"a": 1}, {"a": 2}, {"a": 3, "seed": 4}]},
    {"lhs": {"n": 7, "parameters": {"a": {"low": 0, "high": 1}}}},
    {"sobol": {"n": 8, "parameters": {"a": {"low": 0, "high": 1}}}},
    {"product": [{"grid": {"payload": ["nominal", "paper"]}}, {"list": [{"i": 0}, {"i": 1}]},
                 {"random": {"n": 3, "parameters": {"h": {"low": 0.01, "high": 0.02}}}}]},
]


@pytest.mark.parametrize("design", SIZED, ids=[next(iter(d)) + str(i) for i, d in enumerate(SIZED)])
def test_design_size_is_the_number_of_cases_without_making_them(design):
    assert design_size(design) == len(expand_design(design, GROUPS))


def test_an_optimize_design_has_no_size():
    with pytest.raises(ValueError, match="no fixed number"):
        design_size({"optimize": {}})

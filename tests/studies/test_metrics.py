"""Metrics against analytic answers on an exponential error e(t) = exp(-k t)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from taylor_npc.common.records import RunResult
from taylor_npc.studies.metrics import compute_metrics

K, T, DT = 2.0, 4.0, 1e-4


@pytest.fixture
def run():
    t = np.arange(int(T / DT) + 1) * DT
    e = np.exp(-K * t)
    # Two components whose Euclidean norm is e: 0.6 e and 0.8 e.
    return RunResult(t, {"y1": 1 + 0.6 * e, "y2": 2 + 0.8 * e, "r1": np.ones_like(t),
                         "r2": 2 * np.ones_like(t), "u": -3 * np.sin(t),
                         "x": t.copy(), "x_hat": t + 0.1 * np.cos(t)})


def spec(**kw):
    return {"signals": ["y1", "y2"], "references": ["r1", "r2"], **kw}


def test_rms_max_steady_state(run):
    m = compute_metrics({
        "rms": spec(type="rms_error"),
        "rms_w": spec(type="rms_error", window=[1.0, 2.0]),
        "max_w": spec(type="max_error", window=[1.0, 2.0]),
        "ss": spec(type="steady_state_error", tail=1.0),
    }, run)
    assert m["rms"] == pytest.approx(math.sqrt((1 - math.exp(-2 * K * T)) / (2 * K * T)), rel=1e-6)
    exact_w = math.sqrt((math.exp(-2 * K) - math.exp(-4 * K)) / (2 * K))
    assert m["rms_w"] == pytest.approx(exact_w, rel=1e-6)
    assert m["max_w"] == pytest.approx(math.exp(-K), rel=1e-9)
    assert m["ss"] == pytest.approx((math.exp(-3 * K) - math.exp(-4 * K)) / K, rel=1e-3)


def test_settling_time(run):
    tol = 0.01
    m = compute_metrics({"ts": spec(type="settling_time", tolerance=tol),
                         "never": spec(type="settling_time", tolerance=1e-9)}, run)
    assert m["ts"] == pytest.approx(-math.log(tol) / K, abs=DT)
    assert m["never"] == math.inf


def test_max_control_observer_error_and_limits(run):
    m = compute_metrics({
        "umax": {"type": "max_control", "signals": ["u"]},
        "umax_w": {"type": "max_control", "signals": ["u"], "window": [0, 1]},
        "obs": {"type": "observer_error", "signals": ["x"], "estimates": ["x_hat"]},
        "obs_rms": {"type": "observer_error", "signals": ["x"], "estimates": ["x_hat"],
                    "statistic": "rms", "window": [0, math.pi]},
        "ok": {"type": "met_limits", "limits": {"umax": {"max": 3.0}, "obs": {"max": 0.2}}},
        "not_ok": {"type": "met_limits", "limits": {"umax": {"max": 2.9}}},
    }, run)
    assert m["umax"] == pytest.approx(3.0, rel=1e-6)
    assert m["umax_w"] == pytest.approx(3 * math.sin(1.0), rel=1e-6)
    assert m["obs"] == pytest.approx(0.1)
    assert m["obs_rms"] == pytest.approx(0.1 / math.sqrt(2), rel=1e-4)
    assert (m["ok"], m["not_ok"]) == (1.0, 0.0)


def test_no_result_gives_nan_and_failed_limits():
    m = compute_metrics({"umax": {"type": "max_control", "signals": ["u"]},
                         "ok": {"type": "met_limits", "limits": {"umax": {"max": 3.0}}}}, None)
    assert math.isnan(m["umax"]) and m["ok"] == 0.0


def test_window_without_samples_gives_nan_and_fails_limits(run):
    m = compute_metrics({"r": spec(type="rms_error", window=[10, 11]),
                         "ok": {"type": "met_limits", "limits": {"r": {"max": 1.0}}}}, run)
    assert math.isnan(m["r"]) and m["ok"] == 0.0


def test_mismatched_widths_are_an_error(run):
    with pytest.raises(ValueError, match="differ in width"):
        compute_metrics({"r": {"type": "rms_error", "signals": ["y1", "y2"],
                               "references": ["r1"]}}, run)

"""Metrics of one run, as chosen in the study file's ``metrics`` mapping.

Each metric is ``NAME: {type: TYPE, ...}``. Errors are Euclidean norms over the listed
signals at each instant, e(t) = || y(t) - r(t) ||, with ``signals`` y and
``references`` r paired in order. Windows are closed intervals [t0, t1] of simulated
time in seconds; without one the whole run counts. A metric whose window holds no
sample of a run is NaN for that run.

``rms_error``
    sqrt( (1/(t1-t0)) int_{t0}^{t1} e(t)^2 dt ), trapezoidal rule.
``max_error``
    max e(t) over the window.
``steady_state_error``
    Mean of e(t) over the last ``tail`` seconds (default: the last 10 % of the run).
``settling_time``
    Earliest t (at or after the window start) from which e stays <= ``tolerance`` to
    the end of the run; ``inf`` when it never settles.
``max_control``
    max |u_i(t)| over the listed signals and the window.
``observer_error``
    ``statistic`` (``max`` by default, or ``rms``) of || x(t) - x_hat(t) ||, with
    ``signals`` x and ``estimates`` x_hat.
``met_limits``
    1.0 when every limited metric is finite and within its ``{max, min}``, else 0.0.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from ..common.records import RunResult

__all__ = ["compute_metrics", "error_norm"]

# numpy 2 renamed trapz to trapezoid; the project allows numpy >= 1.24.
_trapezoid = getattr(np, "trapezoid", None) or np.trapz


def _stack(result: RunResult, names: list[str]) -> np.ndarray:
    cols = []
    for n in names:
        a = result.signals[n]
        cols.append(a[:, None] if a.ndim == 1 else a)
    return np.hstack(cols)


def error_norm(result: RunResult, signals: list[str], references: list[str]) -> np.ndarray:
    """e(t) = || y(t) - r(t) || over paired signals, one value per sample."""
    y, r = _stack(result, signals), _stack(result, references)
    if y.shape != r.shape:
        raise ValueError(f"signals {signals} and references {references} differ in width")
    return np.linalg.norm(y - r, axis=1)


class _EmptyWindow(Exception):
    """A window that holds no sample of this run (e.g. a run shorter than its start)."""


def _window(t: np.ndarray, window: list[float] | None) -> np.ndarray:
    if window is None:
        return np.ones_like(t, dtype=bool)
    mask = (t >= window[0]) & (t <= window[1])
    if not mask.any():
        raise _EmptyWindow()
    return mask


def _rms(t: np.ndarray, v: np.ndarray) -> float:
    if t.size < 2 or t[-1] == t[0]:
        return float(np.sqrt(np.mean(v**2)))
    return float(np.sqrt(_trapezoid(v**2, t) / (t[-1] - t[0])))


def _one(spec: Mapping[str, Any], r: RunResult) -> float:
    kind = spec["type"]
    t = r.t
    win = spec.get("window")
    if kind in ("rms_error", "max_error"):
        m = _window(t, win)
        e = error_norm(r, spec["signals"], spec["references"])[m]
        return _rms(t[m], e) if kind == "rms_error" else float(np.max(e))
    if kind == "steady_state_error":
        tail = float(spec.get("tail", 0.1 * (t[-1] - t[0])))
        m = t >= t[-1] - tail
        return float(np.mean(error_norm(r, spec["signals"], spec["references"])[m]))
    if kind == "settling_time":
        t0 = win[0] if win else t[0]
        e = error_norm(r, spec["signals"], spec["references"])
        outside = np.nonzero((e > spec["tolerance"]) & (t >= t0))[0]
        if outside.size == 0:
            return float(t[np.argmax(t >= t0)])
        last = outside[-1]
        return math.inf if last == t.size - 1 else float(t[last + 1])
    if kind == "max_control":
        m = _window(t, win)
        return float(np.max(np.abs(_stack(r, spec["signals"])[m])))
    if kind == "observer_error":
        m = _window(t, win)
        e = error_norm(r, spec["signals"], spec["estimates"])[m]
        return _rms(t[m], e) if spec.get("statistic", "max") == "rms" else float(np.max(e))
    raise ValueError(f"unknown metric type {kind!r}")


def compute_metrics(
    specs: Mapping[str, Mapping[str, Any]], result: RunResult | None
) -> dict[str, float]:
    """Every metric of a run.

    Parameters
    ----------
    specs : mapping
        The study's ``metrics`` mapping.
    result : RunResult or None
        None (a run without signals) gives NaN for every metric and 0.0 for
        ``met_limits``.

    Returns
    -------
    dict of str to float
        NaN for a metric that cannot be computed on a failed run's partial signals.
    """
    out: dict[str, float] = {}
    for name, spec in specs.items():
        if spec["type"] == "met_limits":
            continue
        try:
            out[name] = math.nan if result is None or result.t.size == 0 else _one(spec, result)
        except _EmptyWindow:
            # Not the run's failure: a sweep of the stop time can make some runs end
            # before a metric's window starts.
            out[name] = math.nan
    for name, spec in specs.items():
        if spec["type"] != "met_limits":
            continue
        ok = True
        for ref, lim in spec["limits"].items():
            v = out.get(ref, math.nan)
            if not math.isfinite(v) and not (math.isinf(v) and "min" in lim and "max" not in lim):
                ok = False
            if "max" in lim and not v <= lim["max"]:
                ok = False
            if "min" in lim and not v >= lim["min"]:
                ok = False
        out[name] = 1.0 if ok and result is not None else 0.0
    return out

"""Sweep plots: each metric of a study against each swept parameter.

One swept parameter gives line plots; two give line plots against each (one line per
level of the other) and a heat map over their grid, or a scatter coloured by the metric
when the design sampled them (random, LHS, Sobol); more give line plots against each
with one line per combination of the others. Parameters varied together (a ``zip``,
such as the two diagonal entries of R) are plotted once. Failed runs are drawn as red
crosses (at their metric value when it is finite, on the lower edge otherwise) or
hatched cells, infinite values (a settling time that never came) as triangles on the
upper edge: no run is dropped. The value the paper prints for a parameter is a dashed
line.

The functions take the study index entries (``labels``, ``status``, ``metrics`` of each
run) and return matplotlib Figures; they never read files.
"""

from __future__ import annotations

import math
import re
from typing import Any, Mapping, Sequence

import numpy as np

from .plots import _plt, legend_under_title
from .signals import canonical

__all__ = ["swept_keys", "varied_together", "parameter_label", "metric_label", "line_figure",
           "heatmap_figure", "scatter_figure", "is_grid"]

#: Units of the core backend's parameters (docs/studies.md), for axis labels.
PARAMETER_UNITS: dict[str, str] = {
    "h": "s", "Ts": "s", "t_final": "s", "theta": "1/s", "tau_max": "N m",
    "delta_m2": "kg", "delta_l2": "m", "delta_I2": "kg m²", "f_v": "N m s/rad",
    "f_c": "N m", "m1": "kg", "m2": "kg", "l1": "m", "l2": "m", "lc1": "m", "lc2": "m",
    "I1": "kg m²", "I2": "kg m²", "g": "m/s²", "d": "m", "d_model": "m",
    "v_ref": "m/s", "w_ref": "rad/s", "v_max": "m/s", "w_max": "rad/s",
    "amplitude": "rad", "x0": "m", "y0": "m", "theta0": "rad",
}
PARAMETER_NAMES: dict[str, str] = {
    "R": "control weight R (× I)", "Q1": "weight Q1 (× I2)", "Q2": "weight Q2 (× I2)",
    "Q0": "integral weight Q0 (× I2)", "Q": "weight Q (× I3)", "h": "horizon h",
    "theta": "observer gain θ", "delta_m2": "payload Δm2", "delta_l2": "Δl2",
    "integral": "integral action (0/1)", "printed_alpha": "printed α_k (0/1)",
    "observer": "observer (0/1)", "mismatch": "mismatch (group level)",
    "payload": "payload (group level)", "friction": "friction (group level)",
    "t_final": "simulated time",
}
_FAILED = dict(marker="x", color="red", ms=9, mew=2, ls="none", zorder=5)
_MARKERS = "osD^vP*X"
_INF = dict(marker="^", color="0.3", ms=8, ls="none", zorder=5, mec="k")


def parameter_label(name: str) -> str:
    """Axis label of a parameter: its meaning and unit where known.

    ``component.variable`` names are looked up by their variable, a weight's diagonal
    entry (``controller.R_11``) by its weight (``R``).
    """
    var = name.rpartition(".")[2]
    root = re.sub(r"_(\d)\1$", "", var)
    if name == "experiment.stop":
        root = "t_final"
    text = PARAMETER_NAMES.get(root)
    if text is not None and var != root:
        text = text.split(" (×")[0] + " (diagonal entry)"
    unit = PARAMETER_UNITS.get(var, PARAMETER_UNITS.get(root))
    label = name if text is None else text if name == root else f"{name}: {text}"
    return f"{label} [{unit}]" if unit else label


def metric_label(name: str, spec: Mapping[str, Any], units: Mapping[str, str]) -> str:
    """Axis label of a metric: name and unit (from its signals' units)."""
    kind = spec.get("type", "")
    if kind == "settling_time":
        unit = "s"
    elif kind == "met_limits":
        return f"{name} (met: 1)"
    else:
        sig = dict.fromkeys(units.get(canonical(s), "") for s in spec.get("signals", []))
        unit = ", ".join(u for u in sig if u)
    return f"{name} [{unit}]" if unit else name


def swept_keys(runs: Sequence[Mapping[str, Any]], together: bool = True) -> list[str]:
    """Design keys that take more than one value, in the order they first appear.

    With ``together``, a key varied together with an earlier one (a ``zip`` design:
    each value of one goes with one value of the other) is left out; see
    :func:`varied_together`.
    """
    keys: list[str] = []
    for r in runs:
        keys += [k for k in r.get("labels", {}) if k not in keys]
    keys = [k for k in keys if len({_key(r["labels"].get(k)) for r in runs}) > 1]
    if together:
        dropped = {k for ks in varied_together(runs).values() for k in ks}
        keys = [k for k in keys if k not in dropped]
    return keys


def varied_together(runs: Sequence[Mapping[str, Any]]) -> dict[str, list[str]]:
    """Swept key -> the later keys varied together with it (a ``zip`` design).

    Two keys go together when their values are one-to-one across the runs and either
    equal on every run (the diagonal entries of a weight) or repeated over runs (a zip
    inside a product). Sampled designs (LHS, Sobol), whose values are also one-to-one
    but each used once, are not taken for zips.
    """
    keys = swept_keys(runs, together=False)
    col = {k: [_key(r["labels"].get(k)) for r in runs] for k in keys}
    out: dict[str, list[str]] = {}
    taken: set[str] = set()
    for i, k in enumerate(keys):
        if k in taken:
            continue
        for other in keys[i + 1:]:
            pairs = set(zip(col[k], col[other]))
            one_to_one = len(pairs) == len(set(col[k])) == len(set(col[other]))
            if one_to_one and (col[k] == col[other] or len(set(col[k])) < len(runs)):
                out.setdefault(k, []).append(other)
                taken.add(other)
    return out


def _key(v: Any) -> Any:
    return tuple(v) if isinstance(v, list) else v


def _text(v: Any) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def _levels(values: Sequence[Any]) -> tuple[list[Any], bool]:
    """Distinct values in plotting order; True when all are numbers."""
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
    distinct = list(dict.fromkeys(_key(v) for v in values))
    return (sorted(distinct) if numeric else distinct), numeric


def _log_span(vals: np.ndarray) -> bool:
    vals = vals[np.isfinite(vals)]
    return vals.size > 1 and (vals > 0).all() and vals.max() / vals.min() >= 100.0


def _metric(r: Mapping[str, Any], m: str) -> float:
    v = r.get("metrics", {}).get(m, math.nan)
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def line_figure(study: str, param: str, runs: Sequence[Mapping[str, Any]],
                metrics: Mapping[str, Mapping[str, Any]], others: Sequence[str],
                units: Mapping[str, str], with_: Sequence[str] = (),
                paper_value: float | None = None):
    """Every metric against ``param``, one line per combination of ``others``.

    Parameters
    ----------
    study : str
        Study name, for the title.
    param : str
        The swept parameter on the x axis.
    runs : sequence of mapping
        Index entries with ``labels``, ``status`` and ``metrics``.
    metrics : mapping
        The study's metric definitions by name.
    others : sequence of str
        The other swept parameters; each combination of their values is one line.
    units : mapping of str to str
        Unit of each signal, for the metric labels.
    with_ : sequence of str
        Parameters varied together with ``param`` (named in the axis label).
    paper_value : float, optional
        The value the paper prints for ``param``, drawn as a dashed vertical line.
    """
    plt = _plt()
    names = list(metrics)
    fig, axes = plt.subplots(len(names), 1, figsize=(7.0, 1.9 * len(names) + 1.2),
                             sharex=True, squeeze=False)
    axes = axes[:, 0]
    levels, numeric = _levels([r["labels"].get(param) for r in runs])
    pos = {v: (v if numeric else i) for i, v in enumerate(levels)}
    groups: dict[tuple, list] = {}
    for r in runs:
        groups.setdefault(tuple(_key(r["labels"].get(o)) for o in others), []).append(r)
    # Sampled designs (random, LHS, Sobol) have no levels to group by: one cloud of
    # points, not joined, since the other parameters differ from point to point.
    sampled = len(groups) > 8 or max(len(g) for g in groups.values()) < 2
    if sampled:
        groups = {(): list(runs)}
    handles: dict[str, Any] = {}
    for ax, m in zip(axes, names):
        for gi, (gkey, members) in enumerate(groups.items()):
            members = sorted(members, key=lambda r: levels.index(_key(r["labels"].get(param))))
            x = np.array([pos[_key(r["labels"].get(param))] for r in members], dtype=float)
            if not numeric:  # levels are categories: dodge the lines so none hides another
                x += 0.06 * (gi - (len(groups) - 1) / 2)
            y = np.array([_metric(r, m) for r in members])
            ok = np.array([r["status"] == "ok" for r in members])
            label = (", ".join(f"{o} = {_text(v)}" for o, v in zip(others, gkey)) or
                     (f"runs ({', '.join(others)} sampled too)" if sampled and others else "runs"))
            yy = np.where(ok & np.isfinite(y), y, np.nan)
            (h,) = ax.plot(x, yy, "none" if sampled else "-", marker=_MARKERS[gi % len(_MARKERS)],
                           color=f"C{gi % 10}", label=label)
            handles.setdefault(label, h)
            inf = ok & np.isinf(y)
            if inf.any():
                ax.plot(x[inf], np.ones(inf.sum()), transform=ax.get_xaxis_transform(),
                        clip_on=False, **{**_INF, "color": f"C{gi % 10}"})
                handles.setdefault("infinite (never settles)",
                                   ax.plot([], [], **_INF)[0])
            bad = ~ok
            if bad.any():
                fin = bad & np.isfinite(y)
                hf = ax.plot(x[fin], y[fin], **_FAILED)[0] if fin.any() else None
                nf = bad & ~np.isfinite(y)
                if nf.any():
                    hf = ax.plot(x[nf], np.zeros(nf.sum()), transform=ax.get_xaxis_transform(),
                                 clip_on=False, **_FAILED)[0]
                handles.setdefault("failed run", hf)
        vals = np.array([_metric(r, m) for r in runs if r["status"] == "ok"])
        if metrics[m].get("type") == "met_limits":
            ax.set_ylim(-0.15, 1.15)
            ax.set_yticks([0, 1], ["no", "yes"])
        elif _log_span(vals):
            ax.set_yscale("log")
        ax.set_ylabel(metric_label(m, metrics[m], units), fontsize=8)
        if metrics[m].get("description"):
            ax.set_title(metrics[m]["description"], fontsize=8, loc="left")
        ax.grid(True, alpha=0.3)
    if numeric and paper_value is not None:
        for ax in axes:
            h = ax.axvline(paper_value, color="0.4", ls="--", lw=1.0, zorder=0)
        handles[f"the paper's value ({_text(float(paper_value))})"] = h
    if numeric and _log_span(np.array(levels, dtype=float)):
        axes[-1].set_xscale("log")
    elif numeric and len(levels) <= 4:  # a switch or a few cases: tick exactly those
        axes[-1].set_xticks(levels, [_text(v) for v in levels])
    if not numeric:
        axes[-1].set_xticks(range(len(levels)), [_text(v) for v in levels])
    axes[-1].set_xlabel(parameter_label(param)
                        + (f"; with {', '.join(with_)} alike" if with_ else ""))
    if len(groups) == 1 and not others:
        handles.pop("runs", None)  # one line: nothing to tell apart
    legend_under_title(fig, f"{study}: metrics against {param}", handles)
    return fig


def heatmap_figure(study: str, rows: str, cols: str, runs: Sequence[Mapping[str, Any]],
                   metrics: Mapping[str, Mapping[str, Any]], units: Mapping[str, str]):
    """Every metric over the grid of two swept parameters, values written in the cells.

    Failed runs are hatched grey cells reading "failed"; a run missing from the grid
    leaves its cell blank.
    """
    plt = _plt()
    from matplotlib.colors import LogNorm, Normalize
    from matplotlib.patches import Patch

    rlev, _ = _levels([r["labels"].get(rows) for r in runs])
    clev, cnum = _levels([r["labels"].get(cols) for r in runs])
    cell: dict[tuple, Mapping[str, Any]] = {}
    for r in runs:
        cell.setdefault((_key(r["labels"].get(rows)), _key(r["labels"].get(cols))), r)
    names = list(metrics)
    ncol = min(3, len(names))
    nrow = math.ceil(len(names) / ncol)
    w = max(3.2, 0.55 * len(clev) + 1.8)
    fig, axes = plt.subplots(nrow, ncol, figsize=(w * ncol + 0.5, (0.38 * len(rlev) + 1.5) * nrow + 0.8),
                             squeeze=False)
    any_failed = False
    for ax, m in zip(axes.flat, names):
        z = np.full((len(rlev), len(clev)), np.nan)
        failed = np.zeros_like(z, dtype=bool)
        for i, rv in enumerate(rlev):
            for j, cv in enumerate(clev):
                r = cell.get((rv, cv))
                if r is None:
                    continue
                failed[i, j] = r["status"] != "ok"
                z[i, j] = _metric(r, m) if not failed[i, j] else np.nan
        fin = z[np.isfinite(z)]
        met = metrics[m].get("type") == "met_limits"
        norm = (Normalize(0, 1) if met else LogNorm(fin.min(), fin.max()) if _log_span(fin)
                else Normalize(fin.min(), fin.max()) if fin.size else Normalize(0, 1))
        im = ax.imshow(np.where(np.isfinite(z), z, np.nan), norm=norm, cmap="viridis",
                       aspect="auto", origin="lower")
        for i in range(len(rlev)):
            for j in range(len(clev)):
                if failed[i, j]:
                    any_failed = True
                    ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, facecolor="0.85",
                                               hatch="xx", edgecolor="red", lw=0))
                    ax.text(j, i, "failed", ha="center", va="center", fontsize=7, color="red")
                elif (rlev[i], clev[j]) in cell:
                    v = z[i, j]
                    txt = ("yes" if v == 1 else "no") if met else f"{float(v):.4g}"
                    dark = np.isfinite(v) and norm(v) < 0.5
                    ax.text(j, i, txt, ha="center", va="center", fontsize=7,
                            color="white" if dark else "black")
        ax.set_xticks(range(len(clev)), [_text(v) for v in clev], fontsize=7,
                      rotation=45 if cnum and len(clev) > 4 else 0)
        ax.set_yticks(range(len(rlev)), [_text(v) for v in rlev], fontsize=7)
        ax.set_xlabel(parameter_label(cols), fontsize=8)
        ax.set_ylabel(parameter_label(rows), fontsize=8)
        ax.set_title(metric_label(m, metrics[m], units), fontsize=9)
        if not met:
            fig.colorbar(im, ax=ax, fraction=0.05, pad=0.03)
    for ax in list(axes.flat)[len(names):]:
        ax.set_visible(False)
    legend_under_title(fig, f"{study}: metrics over {rows} × {cols}", {"failed run": Patch(facecolor="0.85", hatch="xx", edgecolor="red")}
                if any_failed else {})
    return fig


def is_grid(rows: str, cols: str, runs: Sequence[Mapping[str, Any]]) -> bool:
    """True when the runs fill most of the grid of the two parameters' levels (a grid
    design), False for scattered samples, which a heat map would show as blank cells."""
    rl = {_key(r["labels"].get(rows)) for r in runs}
    cl = {_key(r["labels"].get(cols)) for r in runs}
    cells = {(_key(r["labels"].get(rows)), _key(r["labels"].get(cols))) for r in runs}
    return len(rl) <= 16 and len(cl) <= 16 and len(cells) >= 0.75 * len(rl) * len(cl)


def scatter_figure(study: str, xkey: str, ykey: str, runs: Sequence[Mapping[str, Any]],
                   metrics: Mapping[str, Mapping[str, Any]], units: Mapping[str, str]):
    """Every metric as the colour of a point per run in the plane of two sampled
    parameters; failed runs as red crosses."""
    plt = _plt()
    from matplotlib.colors import LogNorm, Normalize

    names = list(metrics)
    ncol = min(3, len(names))
    nrow = math.ceil(len(names) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.4 * nrow + 0.8), squeeze=False)
    x = np.array([float(r["labels"].get(xkey, np.nan)) for r in runs])
    y = np.array([float(r["labels"].get(ykey, np.nan)) for r in runs])
    ok = np.array([r["status"] == "ok" for r in runs])
    handles: dict[str, Any] = {}
    for ax, m in zip(axes.flat, names):
        z = np.array([_metric(r, m) for r in runs])
        good = ok & np.isfinite(z)
        fin = z[good]
        norm = (LogNorm(fin.min(), fin.max()) if _log_span(fin) else
                Normalize(fin.min(), fin.max()) if fin.size else Normalize(0, 1))
        sc = ax.scatter(x[good], y[good], c=z[good], norm=norm, cmap="viridis", s=30)
        handles.setdefault("run (colour: metric)", sc)
        if (~ok).any():
            handles.setdefault("failed run", ax.plot(x[~ok], y[~ok], **_FAILED)[0])
        fig.colorbar(sc, ax=ax, fraction=0.05, pad=0.03)
        for key, setter in ((xkey, ax.set_xscale), (ykey, ax.set_yscale)):
            vals = x if key == xkey else y
            if _log_span(vals):
                setter("log")
        ax.set_xlabel(parameter_label(xkey), fontsize=8)
        ax.set_ylabel(parameter_label(ykey), fontsize=8)
        ax.set_title(metric_label(m, metrics[m], units), fontsize=9)
    for ax in list(axes.flat)[len(names):]:
        ax.set_visible(False)
    legend_under_title(fig, f"{study}: metrics over sampled {xkey} × {ykey}", handles)
    return fig

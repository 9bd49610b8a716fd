"""The report of an optimisation study (design kind ``optimize``), from its archive.

Reads the study folder's ``optimization.json`` (the optimiser's index, written by
:mod:`taylor_npc.studies.optimize` from Optuna's journal), its ``manifest.json`` and the
run files; never Optuna's journal itself, so a report needs no Optuna. Drawn per study:

``tuning_<study>_history.png``
    Each objective per trial: feasible trials as dots, infeasible ones hollow, failed
    ones as red crosses on the upper edge, the best feasible value so far as a line,
    the baselines named.
``tuning_<study>_importance.png``
    Optuna's PED-ANOVA importance of each parameter for each objective.
``tuning_<study>_pareto.png`` (several objectives) or ``tuning_<study>_tradeoff.png``
    (one objective with constraints)
    The first two objectives against each other with the Pareto front and the
    baselines; or the objective against each constrained metric with its limit.
``tuning_<study>_best.png``
    The best trial's run beside the baselines' runs, the rows of the paper's figures
    (:data:`taylor_npc.report.plots.ARM_TRACKING_ROWS` or ``ARM_INTEGRAL_ROWS``).

The text says whether the best trial beats each baseline, by how much and at what value
of the constrained metrics (for several objectives: the front's best first objective at
no more of the second than the baseline).
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..common.records import unjson_float

__all__ = ["RECORD", "is_optimization", "read_record", "section", "compare"]

RECORD = "optimization.json"
_FAILED = dict(marker="x", color="red", ms=8, mew=2, ls="none", zorder=5)

UNICYCLE_ROWS: list = [
    ("x, y [m]", "linear", [("x_ref", lambda s: s["Z_ref"][:, 0], dict(color="k", ls="--")),
                            ("x", lambda s: s["Z"][:, 0], dict(color="C0")),
                            ("y_ref", lambda s: s["Z_ref"][:, 1], dict(color="0.5", ls="--")),
                            ("y", lambda s: s["Z"][:, 1], dict(color="C1"))]),
    ("e_r [m]", "log", [("position error e_r", lambda s: np.maximum(s["e_r"], 1e-12),
                         dict(color="C2"))]),
    ("v [m/s], w [rad/s]", "symlog", [("v", lambda s: s["U"][:, 0], dict(color="C0")),
                                      ("w", lambda s: s["U"][:, 1], dict(color="C1"))]),
]


def _decode(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _decode(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_decode(x) for x in v]
    return unjson_float(v)


def read_record(study_dir: str | Path) -> dict[str, Any] | None:
    """``optimization.json`` of a study folder with its numbers decoded, or None."""
    p = Path(study_dir) / RECORD
    if not p.is_file():
        return None
    rec = _decode(json.loads(p.read_text(encoding="utf-8")))
    for k in ("trials", "objectives", "constraints", "best"):
        if not isinstance(rec.get(k), list):
            raise ValueError(f"{p}: {k}: expected a list")
    return rec


def is_optimization(study_dir: str | Path) -> bool:
    """True for the folder of an optimisation study."""
    return (Path(study_dir) / RECORD).is_file()


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, (int, float)):
        return f"{float(v):.4g}"
    return str(v)


def _value(t: Mapping[str, Any], metric: str) -> float:
    try:
        return float(t["metrics"].get(metric, math.nan))
    except (TypeError, ValueError):
        return math.nan


def _change(new: float, old: float) -> str:
    if not (math.isfinite(new) and math.isfinite(old)) or old == 0:
        return "n/a"
    pct = (new - old) / abs(old) * 100.0
    ratio = f", {old / new:.3g}x smaller" if 0 < new < old and old / new >= 3 else ""
    return f"{pct:+.1f} %{ratio}"


def compare(rec: Mapping[str, Any]) -> list[str]:
    """Sentences: the best trial (or the front) against each baseline.

    For one objective: the objective's change and the constrained metrics of both. For
    several: of the front's trials that need no more of the second objective than the
    baseline, the best in the first, and how many front trials dominate the baseline.
    """
    by = {t["number"]: t for t in rec["trials"]}
    objectives = rec["objectives"]
    cons = [c["metric"] for c in rec["constraints"]]
    out = []
    if not rec["best"]:
        return ["No trial is feasible yet: nothing to compare."]
    for bname, n in rec["baselines"].items():
        base = by.get(n)
        if base is None or base["state"] != "COMPLETE":
            out.append(f"Baseline *{bname}* (trial {n}) did not complete.")
            continue
        if len(objectives) == 1:
            m, d = objectives[0]["metric"], objectives[0]["direction"]
            best = by[rec["best"][0]]
            b, v = _value(base, m), _value(best, m)
            better = v < b if d == "minimize" else v > b
            extra = "; ".join(f"`{c}` {_fmt(_value(best, c))} against {_fmt(_value(base, c))}"
                              for c in dict.fromkeys(cons) if c != m)
            feas = "" if base["feasible"] else " (the baseline itself breaks the constraints)"
            if best["number"] == n:
                out.append(f"Baseline *{bname}* (trial {n}) is the best trial: none of the "
                           f"{len(rec['trials']) - 1} others beat its `{m}` of {_fmt(b)}"
                           " within the constraints.")
                continue
            out.append(f"Against baseline *{bname}* (trial {n}){feas}: best trial "
                       f"{best['number']} {'beats' if better else 'does not beat'} it, `{m}` "
                       f"{_fmt(b)} → {_fmt(v)} ({_change(v, b)})"
                       + (f", at {extra}" if extra else "") + ".")
            continue
        (m1, d1), (m2, d2) = [(o["metric"], o["direction"]) for o in objectives[:2]]
        sign1, sign2 = (1 if d1 == "minimize" else -1), (1 if d2 == "minimize" else -1)
        front = [by[k] for k in rec["best"]]
        b1, b2 = _value(base, m1), _value(base, m2)
        within = [t for t in front if sign2 * _value(t, m2) <= sign2 * b2]
        dominating = [t for t in front
                      if sign1 * _value(t, m1) <= sign1 * b1 and sign2 * _value(t, m2) <= sign2 * b2
                      and (_value(t, m1) != b1 or _value(t, m2) != b2)]
        text = (f"Against baseline *{bname}* (trial {n}: `{m1}` {_fmt(b1)}, `{m2}` {_fmt(b2)}): "
                f"{len(dominating)} of the {len(front)} front trials dominate it")
        if within:
            t = min(within, key=lambda t: sign1 * _value(t, m1))
        if within and t["number"] == n:
            text += (f"; it is on the front itself: no trial has a better `{m1}` at no more "
                     f"`{m2}`")
        elif within:
            text += (f"; at no more `{m2}` than it, the best `{m1}` is {_fmt(_value(t, m1))} "
                     f"(trial {t['number']}, `{m2}` {_fmt(_value(t, m2))}; {_change(_value(t, m1), b1)})")
        out.append(text + ".")
    return out


def _showcase(rec: Mapping[str, Any]) -> int | None:
    """The trial whose run is drawn: the best, or for several objectives the front's
    best first objective at no more of the second than the first baseline."""
    if not rec["best"]:
        return None
    if len(rec["objectives"]) == 1:
        return rec["best"][0]
    by = {t["number"]: t for t in rec["trials"]}
    (m1, d1), (m2, d2) = [(o["metric"], o["direction"]) for o in rec["objectives"][:2]]
    s1, s2 = (1 if d1 == "minimize" else -1), (1 if d2 == "minimize" else -1)
    front = [by[k] for k in rec["best"]]
    base = next((by[n] for n in rec["baselines"].values() if n in by
                 and by[n]["state"] == "COMPLETE"), None)
    if base is not None:
        within = [t for t in front if s2 * _value(t, m2) <= s2 * _value(base, m2)]
        front = within or front
    return min(front, key=lambda t: s1 * _value(t, m1))["number"]


# --- figures ------------------------------------------------------------------------------


def _log_axis(vals: Sequence[float]) -> bool:
    v = np.asarray([x for x in vals if math.isfinite(x)])
    return v.size > 1 and bool((v > 0).all()) and v.max() / v.min() >= 100.0


def history_figure(rec: Mapping[str, Any], title: str, labels: Mapping[str, str]):
    """Each objective per trial, and the best feasible value so far."""
    from .plots import _plt

    plt = _plt()
    objectives = rec["objectives"]
    fig, axes = plt.subplots(len(objectives), 1, figsize=(7.4, 2.9 * len(objectives) + 0.9),
                             sharex=True, squeeze=False)
    trials = rec["trials"]
    for i, o in enumerate(objectives):
        ax, m = axes[i, 0], o["metric"]
        sign = 1.0 if o["direction"] == "minimize" else -1.0
        done = [t for t in trials if t["state"] == "COMPLETE"]
        vals = [t["values"][i] for t in done]
        log = _log_axis(vals)
        feas = [t for t in done if t["feasible"]]
        infeas = [t for t in done if not t["feasible"]]
        ax.plot([t["number"] for t in feas], [t["values"][i] for t in feas], "o", color="C0",
                ms=5, label="feasible trial")
        if infeas:
            ax.plot([t["number"] for t in infeas], [t["values"][i] for t in infeas], "o",
                    mfc="none", mec="C1", ms=6, label="breaks a constraint")
        best, xs, ys = math.inf, [], []
        for t in sorted(done, key=lambda t: t["number"]):
            if t["feasible"] and sign * t["values"][i] < best:
                best = sign * t["values"][i]
            if math.isfinite(best):
                xs.append(t["number"])
                ys.append(sign * best)
        if xs:
            ax.step(xs + [trials[-1]["number"]], ys + [ys[-1]], where="post", color="k", lw=1.2,
                    label="best feasible so far")
        if log:
            ax.set_yscale("log")
        failed = [t["number"] for t in trials if t["state"] == "FAIL"]
        if failed:
            top = ax.get_ylim()[1]
            ax.plot(failed, [top] * len(failed), clip_on=False, label="failed run", **_FAILED)
        for bname, n in rec["baselines"].items():
            t = next((t for t in done if t["number"] == n), None)
            if t is not None:
                ax.annotate(bname, (n, t["values"][i]), textcoords="offset points",
                            xytext=(5, 5), fontsize=8)
        if len(objectives) == 1 and rec["best"]:
            b = next(t for t in trials if t["number"] == rec["best"][0])
            ax.plot([b["number"]], [b["values"][i]], "*", color="C3", ms=14, zorder=6,
                    label=f"best: trial {b['number']}")
        ax.set_ylabel(labels.get(m, m))
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    axes[-1, 0].set_xlabel("trial")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def importance_figure(rec: Mapping[str, Any], title: str):
    """Parameter importances (PED-ANOVA), one group of bars per objective."""
    from .plots import _plt

    plt = _plt()
    imp = rec["importances"]
    params = list(rec["parameters"])
    fig, ax = plt.subplots(figsize=(7.0, 0.5 * len(params) * max(1, len(imp)) + 1.6))
    h = 0.8 / max(1, len(imp))
    for i, (m, vals) in enumerate(imp.items()):
        y = np.arange(len(params)) + i * h
        ax.barh(y, [vals.get(p, 0.0) for p in params], height=h, label=m, color=f"C{i}")
    ax.set_yticks(np.arange(len(params)) + h * (len(imp) - 1) / 2, params)
    ax.invert_yaxis()
    ax.set_xlabel("importance (PED-ANOVA, sums to 1 per objective)")
    ax.set_xlim(0, 1)
    ax.grid(True, axis="x", alpha=0.3)
    ax.legend(fontsize=8, title="objective", title_fontsize=8)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return fig


def front_figure(rec: Mapping[str, Any], x: str, y: str, title: str, labels: Mapping[str, str],
                 limit: float | None = None, front: Sequence[int] = ()):
    """``y`` against ``x`` over the complete trials: feasible, infeasible, the front (or
    the best), the baselines circled and named, a constraint's limit as a line."""
    from .plots import _plt

    plt = _plt()
    done = [t for t in rec["trials"] if t["state"] == "COMPLETE"]
    fig, ax = plt.subplots(figsize=(7.4, 5.4))
    feas = [t for t in done if t["feasible"]]
    infeas = [t for t in done if not t["feasible"]]
    ax.plot([_value(t, x) for t in feas], [_value(t, y) for t in feas], "o", color="0.55", ms=5,
            label="feasible trial")
    if infeas:
        ax.plot([_value(t, x) for t in infeas], [_value(t, y) for t in infeas], "o", mfc="none",
                mec="C1", ms=6, label="breaks a constraint")
    pts = sorted((_value(t, x), _value(t, y), t["number"]) for t in done if t["number"] in front)
    if pts:
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-" if len(pts) > 1 else "*",
                color="C3", ms=7 if len(pts) > 1 else 14, lw=1.2, zorder=5,
                label="Pareto front" if len(pts) > 1 else f"best: trial {pts[0][2]}")
    for bname, n in rec["baselines"].items():
        t = next((t for t in done if t["number"] == n), None)
        if t is not None:
            ax.plot([_value(t, x)], [_value(t, y)], "o", ms=14, mfc="none", mec="k", mew=1.4)
            ax.annotate(f"{bname} (trial {n})", (_value(t, x), _value(t, y)),
                        textcoords="offset points", xytext=(8, -14), fontsize=8)
    if limit is not None:
        ax.axvline(limit, color="C1", ls="--", lw=1.2, label=f"limit {x} = {limit:g}")
    if _log_axis([_value(t, x) for t in done]):
        ax.set_xscale("log")
    if _log_axis([_value(t, y) for t in done]):
        ax.set_yscale("log")
    ax.set_xlabel(labels.get(x, x))
    ax.set_ylabel(labels.get(y, y))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return fig


# --- the section --------------------------------------------------------------------------


@dataclass
class _Cited:
    """A run a figure is drawn from, cited as the report cites runs."""

    study: Any
    run: dict[str, Any]

    def cite(self) -> str:
        return f"{self.study.name} / [{self.run['id'][:10]}]({self.study.link(self.run)})"


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def section(st: Any, out: Path, read: Callable[[Path], tuple[np.ndarray, dict]],
            Figure: Any) -> tuple[list[str], list[Any]]:
    """The markdown lines and figures of one optimisation study.

    Parameters
    ----------
    st : StudyIndex
        The study folder (:func:`taylor_npc.report.document.load_index`).
    out : Path
        Where the figures go.
    read : callable
        ``read(path) -> (t, signals)`` of a run file, in the figures' columns.
    Figure : type
        :class:`taylor_npc.report.document.Figure`.
    """
    from . import plots
    from .signals import UNITS
    from .sweeps import metric_label

    rec = read_record(st.dir)
    assert rec is not None
    slug = _slug(st.name)
    labels = {m: metric_label(m, spec, UNITS) for m, spec in st.metrics.items()}
    by = {t["number"]: t for t in rec["trials"]}
    runs = {r["labels"].get("trial"): r for r in st.runs}
    objectives = [(o["metric"], o["direction"]) for o in rec["objectives"]]
    states = [t["state"] for t in rec["trials"]]
    n_feasible = sum(t["feasible"] for t in rec["trials"])

    def link(n: int) -> str:
        r = runs.get(n)
        return f"[{r['id'][:10]}]({st.link(r)})" if r is not None else "—"

    journal = os.path.relpath(st.dir / rec["storage"], st.root or st.dir)
    sampler = rec["sampler"] + (f" {rec['sampler_options']}" if rec["sampler_options"] else "")
    md = [f"**Optimisation** `{rec['optuna_study']}`: {sampler}, seed {rec['seed']}, "
          f"batch {rec['batch']}; {states.count('COMPLETE') + states.count('FAIL')} of "
          f"{rec['trials_requested']} trials finished, {n_feasible} feasible, "
          f"{states.count('FAIL')} failed. "
          + "Objectives: " + ", ".join(f"{d} `{m}`" for m, d in objectives) + ". "
          + ("Constraints: " + ", ".join(f"`{c['text']}`" for c in rec["constraints"]) + ". "
             if rec["constraints"] else "")
          + f"The optimiser's state: [`{journal}`]({journal}) (`optuna-dashboard {journal}` "
            "shows it).", ""]
    params = list(rec["parameters"])
    mets = list(dict.fromkeys([m for m, _ in objectives] + [c["metric"] for c in rec["constraints"]]))
    rows = [(f"best (trial {n})" if len(objectives) == 1 else f"front (trial {n})", n)
            for n in rec["best"]]
    rows += [(f"baseline *{b}* (trial {n})", n) for b, n in rec["baselines"].items()]
    if rows:
        md += ["| trial | " + " | ".join(f"`{p}`" for p in params) + " | "
               + " | ".join(f"`{m}`" for m in mets) + " | feasible | run |",
               "|---|" + "---|" * (len(params) + len(mets) + 2)]
        for name, n in rows:
            t = by[n]
            md.append(f"| {name} | " + " | ".join(_fmt(t["params"].get(p, "")) for p in params)
                      + " | " + " | ".join(_fmt(_value(t, m)) for m in mets)
                      + f" | {'yes' if t['feasible'] else 'no'} | {link(n)} |")
        md.append("")
    md += [f"* {line}" for line in compare(rec)] + [""]

    figs = []

    def save(fig: Any, name: str, caption: str, used: Sequence[Any] = ()) -> None:
        plots.save(fig, out / name, tight=False)
        figs.append(Figure(name, caption, list(used)))

    save(history_figure(rec, f"{st.name}: optimisation history", labels),
         f"tuning_{slug}_history.png",
         f"{st.name}: every objective per trial, the best feasible value so far; failed "
         "trials as red crosses.")
    if rec["importances"]:
        save(importance_figure(rec, f"{st.name}: parameter importances"),
             f"tuning_{slug}_importance.png",
             f"{st.name}: how much each parameter decides each objective (Optuna's PED-ANOVA "
             "over the complete trials).")
    if len(objectives) >= 2:
        save(front_figure(rec, objectives[1][0], objectives[0][0],
                          f"{st.name}: {objectives[0][0]} against {objectives[1][0]}", labels,
                          front=rec["best"]),
             f"tuning_{slug}_pareto.png",
             f"{st.name}: the Pareto front of {objectives[0][0]} and {objectives[1][0]} "
             "(red), every trial, the baselines circled.")
    elif rec["constraints"]:
        c = rec["constraints"][0]
        save(front_figure(rec, c["metric"], objectives[0][0],
                          f"{st.name}: {objectives[0][0]} against {c['metric']}", labels,
                          limit=c["limit"], front=rec["best"]),
             f"tuning_{slug}_tradeoff.png",
             f"{st.name}: the objective against the constrained metric `{c['metric']}` and "
             "its limit; the best feasible trial starred, the baselines circled.")
    show = _showcase(rec)
    if show is not None and runs.get(show) is not None:
        chosen: dict[str, tuple[Any, np.ndarray, dict]] = {}
        for title, n in [(f"trial {show} (tuned)", show)] + [
                (f"{b} (trial {n})", n) for b, n in list(rec["baselines"].items())[:2]]:
            r = runs.get(n)
            if r is not None and r["status"] == "ok" and r["id"] not in [c[0].run["id"] for c in chosen.values()]:
                t, s = read(st.file(r))
                chosen[title] = (_Cited(st, r), t, s)
        first_signals = next(iter(chosen.values()))[2] if chosen else {}
        if "q" in first_signals or "Z" in first_signals:
            integral = st.parameters.get(runs[show]["id"], {}).get("controller.integral") == 1.0
            rows_ = (UNICYCLE_ROWS if "Z" in first_signals else
                     plots.ARM_INTEGRAL_ROWS if integral else plots.ARM_TRACKING_ROWS)
            fig = plots.side_by_side({k: (t, s) for k, (_, t, s) in chosen.items()}, rows_,
                                     f"{st.name}: the tuned trial against the baselines")
            save(fig, f"tuning_{slug}_best.png",
                 f"{st.name}: the run of trial {show}"
                 + (" (the best)" if len(objectives) == 1 else
                    " (of the front, the best first objective at no more of the second than "
                    "the first baseline)")
                 + " beside the baselines' runs, with the rows of the paper's figures.",
                 [c for c, _, _ in chosen.values()])
    return md, figs

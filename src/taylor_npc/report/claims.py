"""The paper claim by claim (issue 16): the claims table, and the figures it rests on.

Everything here is drawn from the archive (the studies' ``manifest.json`` and run files)
except the eigenvalues of Section 2.1, which are computed from the gains the code derives
(:mod:`taylor_npc.control.gains`), as the paper computes them from its law.

* :func:`claims_table` -- every quantitative or qualitative claim of Sections 2-3 with
  the figure measured for it (its definition: norm or joint, window), the run it comes
  from and a verdict: *reproduced*, *differs* (with the erratum or reading it rests on)
  or *not checkable* (the paper gives nothing to check against). Verdict thresholds are
  physical statements fixed before looking at the runs (1 mm for "tracks", 0.1 degree
  for "tight", 1 mrad for "no offset"), never fitted to the output.
* :func:`unicycle_readings_figure` -- Figs. 1-3 for both readings of (29), side by side.
* :func:`pareto_figure` -- tracking error against peak torque over an R sweep.
* :func:`sensitivity_table` -- how much each open modelling choice moves the mismatch
  figures, against the project's base choice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np

__all__ = ["Claim", "CLAIMS", "claims_table", "find_run", "unicycle_readings_figure",
           "pareto_figure", "sensitivity_table", "fmt"]

DEG = math.pi / 180.0


def fmt(v: float) -> str:
    """A measured figure as the report prints it: 4 significant digits (``summary.csv``
    has it in full)."""
    return f"{float(v):.4g}"


def _close(x: Any, v: float) -> bool:
    try:
        return math.isclose(float(x), float(v), rel_tol=1e-6, abs_tol=1e-300)
    except (TypeError, ValueError):
        return False


def find_run(studies: Sequence[Any], study: str, criteria: Mapping[str, float]):
    """``(StudyIndex, run)`` of the first ok run of ``study`` whose parameters match."""
    for st in studies:
        if st.name != study:
            continue
        for r in st.runs:
            p = st.parameters.get(r["id"], {})
            if r["status"] == "ok" and all(k in p and _close(p[k], v) for k, v in criteria.items()):
                return st, r
    return None


@dataclass(frozen=True)
class Claim:
    """One claim of the paper and how it is checked.

    ``study``, ``criteria`` and ``metric`` pick the measured figure from the archive;
    ``verdict(value)`` returns ``(verdict, why)``.  A claim with ``study = None`` is
    checked by ``compute()`` (the eigenvalues of Section 2.1), which returns
    ``(figure text, verdict, why)``.
    """

    where: str
    text: str
    definition: str
    study: str | None = None
    criteria: Mapping[str, float] | None = None
    metric: str | None = None
    verdict: Callable[[float], tuple[str, str]] | None = None
    compute: Callable[[], tuple[str, str, str]] | None = None


def _roots(r: int, h: float = 0.01) -> np.ndarray:
    from ..control.gains import characteristic_polynomial

    return np.roots(characteristic_polynomial(r, h))


def _eig_r1() -> tuple[str, str, str]:
    h = 0.01
    lam = _roots(1, h)
    ok = np.allclose(lam, [-1.5 / h], rtol=1e-12)
    return (f"s = {lam[0].real:.6g} 1/s at h = 0.01 (paper: -3/(2h) = {-1.5 / h:.6g})",
            "reproduced" if ok else "differs", "roots of (8), its coefficients from the cost (6)")


def _eig_r2() -> tuple[str, str, str]:
    h = 0.01
    lam = sorted(_roots(2, h), key=lambda z: z.imag)
    want = -5.0 / (4 * h) * (1 + 1j * math.sqrt(17.0 / 15.0))
    ok = any(abs(x - want) < 1e-9 * abs(want) for x in lam)
    return (f"s = {lam[1].real:.6g} ± {abs(lam[1].imag):.6g}j 1/s at h = 0.01 (paper: "
            f"-5/(4h)(1 ± j sqrt(17/15)) = {want.real:.6g} ± {abs(want.imag):.6g}j)",
            "reproduced" if ok else "differs", "roots of (8) for r = 2")


def _routh() -> tuple[str, str, str]:
    stable = {r: bool(np.all(_roots(r, 1.0).real < 0)) for r in range(1, 8)}
    ok = all(stable[r] for r in range(1, 5)) and not any(stable[r] for r in range(5, 8))
    text = ", ".join(f"r = {r}: {'stable' if v else 'unstable'}" for r, v in stable.items())
    return text, "reproduced" if ok else "differs", "roots of (8), r = 1..7"


def _below(limit: float, unit: str, basis_ok: str, basis_no: str):
    def verdict(v: float) -> tuple[str, str]:
        if v < limit:
            return "reproduced", f"below {limit:g} {unit}; {basis_ok}"
        return "differs", f"not below {limit:g} {unit}; {basis_no}"
    return verdict


def _not_checkable(why: str):
    return lambda v: ("not checkable", why)


_ARM_TIGHT = {"controller.R_11": 1e-12, "plant.delta_m2": 0.0}
_ARM_PRINTED = {"controller.R_11": 1e-8, "plant.delta_m2": 0.0}
_MIS_BASE = {"controller.observer": 1.0, "controller.observer_cubic": 0.0,
             "plant.coulomb_width": 0.01, "plant.delta_l2": 0.3}

CLAIMS: list[Claim] = [
    Claim("Sec. 2.1, r = 1", "closed-loop error eigenvalue -3/(2h)", "computed from the derived gains",
          compute=_eig_r1),
    Claim("Sec. 2.1, r = 2", "eigenvalues -5/(4h)(1 ± j sqrt(17/15))", "computed from the derived gains",
          compute=_eig_r2),
    Claim("Sec. 2.1", "error dynamics (8) stable only for r <= 4 (Routh)", "computed from (8)",
          compute=_routh),
    Claim("Sec. 3.1, Figs. 1-2", "“the mobile robot tracks the reference trajectory successfully”, "
          "(29) read literally", "e_r = ||(x, y) - (x_ref, y_ref)||, mean over the last 1 s of 3 s",
          "unicycle-readings", {"reference.offset_reading": 0.0}, "e_r_final",
          _below(1e-3, "m", "", "erratum 7: the literal (29) moves the reference with G_bar (no d "
                 "terms) while the plant (28) has them; the residual is the relative equilibrium "
                 "of docs/derivation.md section 9 (0.2636 m at d = 0.5)")),
    Claim("Sec. 3.1, Figs. 1-2", "“tracks the reference trajectory successfully”, reference read as "
          "the off-axis point of a reference unicycle", "e_r as above, mean over the last 1 s of 3 s",
          "unicycle-readings", {"reference.offset_reading": 1.0}, "e_r_final",
          _below(1e-3, "m", "erratum 7, offset reading: Z_ref_dot = G(theta_ref) U_ref", "")),
    Claim("Sec. 3.2, Figs. 4-5", "“the state x(t) tracks tightly the reference”, printed weights "
          "(R = 1e-8 I2)", "RMS for t >= 0.5 s of ||q - q_ref|| (Euclidean norm over both joints), "
          "nominal arm, 3 s", "arm-pareto-R", _ARM_PRINTED, "e_rms",
          _below(0.1 * DEG, "rad (0.1 degree)", "", "erratum 6: with the printed R the M R M term "
                 "dominates P and the law is a weak PD-like loop")),
    Claim("Sec. 3.2, Figs. 4-5", "“tracks tightly”, tight R = 1e-12 I2 (the project's preset)",
          "RMS for t >= 0.5 s of ||q - q_ref||, both joints, nominal arm, 3 s",
          "arm-pareto-R", _ARM_TIGHT, "e_rms",
          _below(0.1 * DEG, "rad (0.1 degree)", "only with R ||M||^2 << h^5 (Q1 + 4 Q2)/20 "
                 "(erratum 6)", "")),
    Claim("Sec. 3.2, Fig. 7", "torques “inside the saturation limits”, printed weights",
          "peak |tau| over both joints and the whole 3 s run, N m", "arm-pareto-R", _ARM_PRINTED,
          "tau_peak", _not_checkable("the paper gives no limit (it cites Lee and Khalil, 1997; "
                                     "Spong et al., 1992); the figure is the peak to compare")),
    Claim("Sec. 3.2, Fig. 7", "torques “inside the saturation limits”, tight R",
          "peak |tau| over both joints and the whole 3 s run (observer transient included), N m",
          "arm-pareto-R", _ARM_TIGHT, "tau_peak",
          _not_checkable("no limit given; the peak comes from the observer's start x_hat(0) = 0 "
                         "against x(0) = 0.1 (theta = 50 1/s, not given in the paper)")),
    Claim("Sec. 3.2, Fig. 6", "Gauthier's observer converges from a non-zero initial estimation "
          "error (0.1 rad per joint)", "max over t in [2.5, 3] s of ||x - x_hat|| (q and q_dot, "
          "both joints), nominal arm, tight R, theta = 50 1/s", "arm-pareto-R", _ARM_TIGHT,
          "obs_err", _below(1e-4, "(1e-3 of the initial error)", "the floor that remains is "
                            "the line through two samples of y between samples (docs/derivation.md "
                            "section 7), not the observer", "")),
    Claim("Sec. 3.2, Fig. 8 (a)", "“the uncertainties induce a short steady-state error in q2” "
          "(no integral action)", "mean |q2 - q2_ref| over the last 2 s of 20 s, joint 2 alone, "
          "tight R, observer", "arm-sensitivity", {**_MIS_BASE, "controller.integral": 0.0}, "e2_ss",
          lambda v: (("reproduced", "a steady error remains, as the robustness analysis "
                      "(S = {e1 != 0, e2 = 0}) predicts; most of it is the observer's model bias "
                      "(see the measured-velocity row)") if v > 1e-3 else
                     ("differs", "no steady error above 1 mrad"))),
    Claim("Sec. 3.2, Fig. 8 (a)", "steady-state error without integral action, measured velocities "
          "instead of the observer", "mean |q2 - q2_ref| over the last 2 s of 20 s, joint 2",
          "arm-sensitivity", {"controller.observer": 0.0, "controller.integral": 0.0}, "e2_ss",
          _not_checkable("not in the paper: separates the observer's bias from the law's own "
                         "offset")),
    Claim("Sec. 2.3 and 3.2, Fig. 8 (b)", "with integral action “the tracking error converges "
          "towards the origin”, “uncertainties have no effect on the state tracking error”",
          "mean |q2 - q2_ref| over the last 2 s of 20 s, joint 2, tight R, Q0 = 1e4 I2",
          "arm-sensitivity", {**_MIS_BASE, "controller.integral": 1.0}, "e2_ss",
          _below(1e-3, "rad", "integral action removes the offset",
                 "reduced against (a) but not removed within 20 s; the figure depends on the "
                 "Coulomb smoothing width (erratum 4, see the sensitivity table)")),
    Claim("Sec. 4 and (18)", "“the boundedness can be made small by reducing the penalty on the "
          "control torque”", "RMS for t >= 0.5 s of ||q - q_ref||, nominal arm: R = 1e-14 against "
          "R = 1e-6", "arm-pareto-R", {"controller.R_11": 1e-14, "plant.delta_m2": 0.0}, "e_rms",
          None),
]


def _pareto_verdict(studies) -> tuple[str, str]:
    lo = find_run(studies, "arm-pareto-R", {"controller.R_11": 1e-14, "plant.delta_m2": 0.0})
    hi = find_run(studies, "arm-pareto-R", {"controller.R_11": 1e-6, "plant.delta_m2": 0.0})
    if not (lo and hi):
        return "not checkable", "the R sweep is not in the archive"
    a, b = lo[1]["metrics"]["e_rms"], hi[1]["metrics"]["e_rms"]
    return (("reproduced", f"the error falls from {fmt(b)} rad at R = 1e-6 to {fmt(a)} rad at "
             "R = 1e-14, at the price of the peak torque (Pareto plot)") if a < b else
            ("differs", "the error does not fall with R"))


def _cell(text: str) -> str:
    """A table cell: a ``|`` of a norm would end the cell."""
    return str(text).replace("|", "\\|")


def claims_table(studies: Sequence[Any]) -> list[str]:
    """The markdown lines of the claims table (empty when no claim's study is archived)."""
    names = {st.name for st in studies}
    if not names & {c.study for c in CLAIMS if c.study}:
        return []
    lines = ["| where | claim | measured | definition | run | verdict | why |",
             "|---|---|---|---|---|---|---|"]
    for c in CLAIMS:
        if c.compute is not None:
            figure, verdict, why = c.compute()
            lines.append(f"| {c.where} | {_cell(c.text)} | {_cell(figure)} | {_cell(c.definition)} "
                         f"| (computed) | **{verdict}** | {_cell(why)} |")
            continue
        hit = find_run(studies, c.study, c.criteria)
        if hit is None:
            lines.append(f"| {c.where} | {_cell(c.text)} | — | {_cell(c.definition)} | study `{c.study}` "
                         "not archived | **not checked** | |")
            continue
        st, r = hit
        v = r["metrics"].get(c.metric, float("nan"))
        verdict, why = c.verdict(v) if c.verdict else _pareto_verdict(studies)
        lines.append(f"| {c.where} | {_cell(c.text)} | `{c.metric}` = {fmt(v)} | {_cell(c.definition)} | "
                     f"{st.name} / [{r['id'][:10]}]({st.link(r)}) | **{verdict}** | {_cell(why)} |")
    return lines


# --- figures ------------------------------------------------------------------------------


def unicycle_readings_figure(runs: Mapping[str, tuple[np.ndarray, Mapping[str, np.ndarray]]]):
    """Figs. 1-3 for each reading of (29), one column each: path, e_r (log), v and w.

    v and w are drawn on a symmetric log axis (linear below 20) so that the first
    commands, hundreds of times the steady ones, stay on the axis.
    """
    from .plots import _plt, legend_under_title

    plt = _plt()
    n = len(runs)
    fig = plt.figure(figsize=(4.6 * n + 0.6, 12.0))
    gs = fig.add_gridspec(4, n, height_ratios=[2.2, 1, 1, 1])
    handles: dict[str, Any] = {}
    first = None
    for c, (label, (t, s)) in enumerate(runs.items()):
        ax = fig.add_subplot(gs[0, c])
        ax.set_title(label, fontsize=10)
        handles.setdefault("reference", ax.plot(s["Z_ref"][:, 0], s["Z_ref"][:, 1], "k--", lw=1.2)[0])
        handles.setdefault("robot (28)", ax.plot(s["Z"][:, 0], s["Z"][:, 1], "C0", lw=1.2)[0])
        ax.plot(s["Z"][0, 0], s["Z"][0, 1], "C0o")
        ax.plot(s["Z_ref"][0, 0], s["Z_ref"][0, 1], "ks")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]" if c == 0 else "")
        ax.grid(True, alpha=0.3)
        e = fig.add_subplot(gs[1, c], sharex=first, sharey=None if first is None else first_e)
        if first is None:
            first, first_e = e, e
        handles.setdefault("e_r = ||(x, y) - (x_ref, y_ref)||",
                           e.semilogy(t, np.maximum(s["e_r"], 1e-12), "C3", lw=1.2)[0])
        e.set_ylabel("e_r [m]" if c == 0 else "")
        e.grid(True, which="both", alpha=0.3)
        for row, (j, name, unit) in enumerate(((0, "v", "m/s"), (1, "w", "rad/s")), start=2):
            a = fig.add_subplot(gs[row, c], sharex=first)
            u = s["U"][:, j]
            handles.setdefault(f"{name}(t)", a.plot(t, u, f"C{j + 1}", lw=1.2)[0])
            a.set_yscale("symlog", linthresh=20.0)
            k = int(np.nanargmax(np.abs(u)))
            a.annotate(f"peak {name} = {u[k]:.4g} {unit} at t = {t[k]:.3g} s", xy=(0.98, 0.06),
                       xycoords="axes fraction", ha="right", fontsize=8)
            a.set_ylabel(f"{name} [{unit}]" if c == 0 else "")
            a.grid(True, which="both", alpha=0.3)
        a.set_xlabel("t [s]")
    legend_under_title(fig, "Figs. 1-3 for both readings of (29): path, position error, inputs",
                       handles, ncol=5)
    return fig


def pareto_figure(points: Mapping[str, Sequence[tuple[float, float, float]]],
                  marks: Mapping[float, str], xlabel: str, ylabel: str, title: str):
    """Tracking error against peak torque, one line per case, each point an R value.

    Parameters
    ----------
    points : mapping of str to list of (R, peak torque, error)
    marks : mapping of R value to label, e.g. ``{1e-8: 'printed'}``: circled and named.
    """
    from .plots import _plt

    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.4, 5.4))
    for i, (case, pts) in enumerate(points.items()):
        pts = sorted(pts)
        x = [p[1] for p in pts]
        y = [p[2] for p in pts]
        ax.loglog(x, y, "o-", color=f"C{i}", label=case, lw=1.2)
        for R, xx, yy in pts:
            ax.annotate(f"R={R:.0e}", (xx, yy), textcoords="offset points", xytext=(4, 4), fontsize=7,
                        color=f"C{i}")
            for Rm, name in marks.items():
                if math.isclose(R, Rm, rel_tol=1e-6):
                    ax.plot([xx], [yy], "o", ms=13, mfc="none", mec="k", mew=1.4)
                    ax.annotate(name, (xx, yy), textcoords="offset points", xytext=(-10, -16),
                                fontsize=8, ha="right")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    return fig


def sensitivity_table(st: Any, metrics: Sequence[str], base: Mapping[str, float],
                      split: str) -> list[str]:
    """Per case of a one-at-a-time study: each metric and its change against the base case.

    ``split`` is the parameter the base is matched within (``controller.integral``); the
    case is named by the parameters it sets beyond the study's fixed ones.
    """
    rows = [r for r in st.runs if r["status"] == "ok"]
    lines = ["| integral | case | " + " | ".join(f"`{m}` | change" for m in metrics) + " | run |",
             "|---|---|" + "---|---|" * len(metrics) + "---|"]
    for r in rows:
        p = st.parameters.get(r["id"], {})
        ref = next((b for b in rows if _close(st.parameters.get(b["id"], {}).get(split), p.get(split))
                    and all(_close(st.parameters.get(b["id"], {}).get(k), v) for k, v in base.items())),
                   None)
        case = ", ".join(f"{k} = {v}" for k, v in r["labels"].items() if k != split) or "base"
        cells = [fmt(p.get(split, float("nan"))), case]
        for m in metrics:
            v = r["metrics"].get(m, float("nan"))
            cells.append(fmt(v))
            if ref is None or ref is r:
                cells.append("—")
            else:
                b = ref["metrics"].get(m, float("nan"))
                cells.append(f"{(v - b) / b * 100:+.1f} %" if b else "—")
        cells.append(f"[{r['id'][:10]}]({st.link(r)})")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


# --- the report's section ----------------------------------------------------------------

_SENSITIVITY_BASE = {"plant.coulomb_width": 0.01, "plant.delta_l2": 0.3, "controller.observer": 1.0,
                     "controller.observer_cubic": 0.0, "controller.observer_substeps": 0.0}


def section(studies: Sequence[Any], out, read, figure_cls) -> tuple[list[str], list[Any]]:
    """The markdown of "The paper, claim by claim" and the figures it drew into ``out``.

    ``read(path) -> (t, signals)`` reads a run file in the figures' columns;
    ``figure_cls(file, caption, runs)`` makes the report's figure records.
    """
    from . import plots

    md: list[str] = []
    figs: list[Any] = []
    table = claims_table(studies)
    if table:
        md += ["## The paper, claim by claim", "",
               "Each claim of Sections 2-3 with the figure measured for it, its definition "
               "(Euclidean norm over both joints, or one joint, and the time window), the run "
               "it comes from, and a verdict. Thresholds are fixed physical statements "
               "(1 mm for “tracks”, 0.1 degree for “tight”, 1 mrad for “no offset”), not fitted "
               "to the runs; the numbers are those of the studies' `summary.csv`, to 4 "
               "significant digits.", ""] + table + [""]
    lit = find_run(studies, "unicycle-readings", {"reference.offset_reading": 0.0})
    off = find_run(studies, "unicycle-readings", {"reference.offset_reading": 1.0})
    if lit and off:
        runs = {"(29) literal: Z_ref_dot = G_bar U_ref": lit, "offset: Z_ref_dot = G(theta_ref) U_ref": off}
        sig = {k: read(st.file(r)) for k, (st, r) in runs.items()}
        name = "claims_unicycle_readings.png"
        plots.save(unicycle_readings_figure(sig), out / name, tight=False)
        figs.append(figure_cls(name, "Figs. 1-3 for both readings of the reference (29): the "
                               "literal reading leaves a constant residual, the offset reading "
                               "none (erratum 7, docs/derivation.md section 9).", []))
        md += [f"![{figs[-1].caption}]({name})", "",
               f"*{figs[-1].caption}* Runs: " + "; ".join(
                   f"{st.name} / [{r['id'][:10]}]({st.link(r)})" for st, r in runs.values()) + ".", ""]
    par = next((st for st in studies if st.name == "arm-pareto-R"), None)
    if par is not None:
        pts: dict[str, list] = {}
        for r in par.runs:
            if r["status"] != "ok":
                continue
            p = par.parameters.get(r["id"], {})
            case = "mismatch (Section 3.2)" if p.get("plant.delta_m2", 0.0) else "nominal"
            pts.setdefault(case, []).append((p["controller.R_11"], r["metrics"]["tau_peak"],
                                             r["metrics"]["e_rms"]))
        if pts:
            name = "claims_pareto_R.png"
            fig = pareto_figure(pts, {1e-8: "printed R", 1e-12: "tight preset"},
                                "peak |tau| over both joints, whole run [N m]",
                                "RMS of ||q - q_ref|| for t >= 0.5 s [rad]",
                                "arm-pareto-R: tracking error against peak torque, R = 1e-14 ... 1e-6")
            plots.save(fig, out / name, tight=False)
            figs.append(figure_cls(name, "Tracking error against peak torque over the R sweep, "
                                   "nominal and mismatched arm; the printed R and the tight "
                                   "preset circled.", []))
            md += [f"![{figs[-1].caption}]({name})", "", f"*{figs[-1].caption}*", "",
                   "| case | R | `tau_peak` [N m] | `e_rms` [rad] |", "|---|---|---|---|"]
            for case, ps in pts.items():
                md += [f"| {case} | {R:.0e} | {fmt(x)} | {fmt(y)} |" for R, x, y in sorted(ps)]
            md += [""]
    sens = next((st for st in studies if st.name == "arm-sensitivity"), None)
    if sens is not None:
        md += ["### How much the open modelling choices move the mismatch figures", "",
               "One choice at a time against the project's base (Coulomb width 0.01 rad/s, "
               "lc2 moved by Delta l2 / 2, one RK4 step of the observer per sample with the "
               "line through two measurements); change in per cent of the base case with the "
               "same integral setting.", ""]
        md += sensitivity_table(sens, ["e2_ss", "e_ss", "obs_err", "tau_max"], _SENSITIVITY_BASE,
                                "controller.integral") + [""]
    return md, figs

"""The paper claim by claim (issue 16): the claims table, and the figures it rests on.

Everything here is drawn from the archive (the studies' ``manifest.json`` and run files)
except the eigenvalues of Section 2.1, which are computed from the gains the code derives
(:mod:`taylor_npc.control.gains`), as the paper computes them from its law, and the
figures a claim's reason quotes from the models (the integral loop's linearised poles,
:mod:`taylor_npc.control.integral_loop`; the unicycle's relative equilibrium) at the
parameters of the archived run.

* :func:`claims_table` -- every quantitative or qualitative claim of Sections 2-3 with
  the figure measured for it (its definition: norm or joint, window), the run it comes
  from and a verdict: *reproduced*, *differs* (with the erratum or reading it rests on)
  or *not checkable* (the paper gives nothing to check against). Verdict thresholds are
  physical statements fixed before looking at the runs (1 mm for "tracks", 0.1 degree
  for "tight", 1 mrad for "no offset"), never fitted to the output. Each row takes its
  run by its full identity (:class:`~taylor_npc.report.select.Need`, the stop time
  included): a study that is archived without that run, or with several candidates, is
  a problem of the report, never a silent substitute.
* :func:`decay_time_constant` -- the time constant of an exponentially decaying error,
  from a fit of the log of its envelope.
* :func:`unicycle_readings_figure` -- Figs. 1-3 for both readings of (29), side by side.
* :func:`pareto_figure` -- tracking error against peak torque over an R sweep.
* :func:`sensitivity_table` -- how much each open modelling choice moves the mismatch
  figures, against the project's base choice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .needs import (ARM, COULOMB, INTEGRAL, MEASURED, MISMATCH, NOMINAL, OBSERVER, PRINTED,
                    PYTHON, SAMPLED, STOP_MISMATCH, STOP_NOMINAL, TIGHT, UNICYCLE)
from .select import Need, SelectionError, describe, select_all, select_one

__all__ = ["Claim", "CLAIMS", "claims_table", "decay_time_constant", "DecayFit",
           "unicycle_readings_figure", "pareto_figure", "sensitivity_table", "fmt",
           "STOP_CONVERGENCE", "PARETO_CASES"]

DEG = math.pi / 180.0
#: The integral action's convergence is measured over 60 s (studies/arm-integral-convergence.yaml).
STOP_CONVERGENCE = 60.0


def fmt(v: float) -> str:
    """A measured figure as the report prints it: 4 significant digits (``summary.csv``
    has it in full)."""
    return f"{float(v):.4g}"


def _close(x: Any, v: float) -> bool:
    try:
        return math.isclose(float(x), float(v), rel_tol=1e-6, abs_tol=1e-300)
    except (TypeError, ValueError):
        return False


# --- the decay of an error ----------------------------------------------------------------


@dataclass(frozen=True)
class DecayFit:
    """:func:`decay_time_constant`'s result.

    Attributes
    ----------
    tau : float
        Time constant, s (NaN when fewer than 3 blocks qualify).
    t0, t1 : float
        Centres of the first and last block fitted, s.
    blocks : int
    max_residual : float
        Largest |log(envelope) - fit| over the blocks: 0.01 means the envelope stays
        within 1 % of one exponential.
    """

    tau: float
    t0: float
    t1: float
    blocks: int
    max_residual: float

    @property
    def exponential(self) -> bool:
        """True when one exponential fits the envelope to 5 %."""
        return math.isfinite(self.tau) and self.max_residual < 0.05


def decay_time_constant(t: np.ndarray, e: np.ndarray, block: float = 1.0,
                        levels: tuple[float, float] = (1e-5, 1e-2),
                        t_min: float = 5.0) -> DecayFit:
    """Time constant of a decaying error: a least-squares line through the log of its
    envelope.

    The envelope is max |e| over consecutive blocks of ``block`` seconds; the blocks that
    start at or after ``t_min`` and whose envelope lies within ``levels`` are fitted,
    ``log(env) = c - t / tau``. The levels are chosen before looking at a run: above
    1e-5 rad the error is far above the loop's numerical floors (integration 1e-10,
    observer 1e-7 rad), below 1e-2 rad it is past the nominal motion.

    Parameters
    ----------
    t, e : ndarray
        Time (s) and error.
    block : float
    levels : (float, float)
    t_min : float

    Returns
    -------
    DecayFit
    """
    t, e = np.asarray(t, float), np.abs(np.asarray(e, float))
    centres, env = [], []
    start = max(t_min, float(t[0])) if t.size else t_min
    while t.size and start + block <= t[-1] + 1e-9:
        k = (t >= start) & (t < start + block)
        if k.any():
            centres.append(start + 0.5 * block)
            env.append(float(np.max(e[k])))
        start += block
    c, m = np.asarray(centres), np.asarray(env)
    keep = (m >= levels[0]) & (m <= levels[1])
    if keep.sum() < 3:
        return DecayFit(math.nan, math.nan, math.nan, int(keep.sum()), math.nan)
    slope, icept = np.polyfit(c[keep], np.log(m[keep]), 1)
    res = np.log(m[keep]) - (slope * c[keep] + icept)
    tau = -1.0 / slope if slope < 0 else math.inf
    return DecayFit(float(tau), float(c[keep][0]), float(c[keep][-1]), int(keep.sum()),
                    float(np.max(np.abs(res))))


# --- evidence a claim's reason may quote ---------------------------------------------------


@dataclass
class Evidence:
    """What a claim's verdict may quote besides its own figure: the run it rests on
    (parameters, signals) and other runs of the archive, each by its full identity."""

    studies: Sequence[Any]
    study: Any
    run: Mapping[str, Any]
    read: Callable[[Any], tuple[np.ndarray, Mapping[str, np.ndarray]]] | None = None
    problems: list[str] = field(default_factory=list)

    @property
    def parameters(self) -> dict[str, float]:
        return self.study.parameters.get(self.run["id"], {})

    def metric(self, need: Need, metric: str) -> float | None:
        """``metric`` of the one run ``need`` names; None when the archive lacks it (an
        ambiguous need is a problem of the report)."""
        try:
            _, r = select_one(self.studies, need, f"evidence {metric}")
        except SelectionError as exc:
            if select_all(self.studies, need):
                self.problems.append(str(exc))
            return None
        return r["metrics"].get(metric)

    def metrics(self, need: Need, metric: str) -> list[float]:
        """``metric`` of every different ok run ``need`` names."""
        return [r["metrics"].get(metric, math.nan) for _, r in select_all(self.studies, need)]

    def q2_error(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Time and q2 - q2_ref of the claim's run (None when no reader is given)."""
        if self.read is None:
            return None
        t, s = self.read(self.study.file(self.run))
        return t, s["q"][:, 1] - s["q_ref"][:, 1]


@dataclass(frozen=True)
class Claim:
    """One claim of the paper and how it is checked.

    ``need`` (its study named) and ``metric`` pick the measured figure from the archive;
    ``verdict(value, evidence)`` returns ``(verdict, why)``; ``more(evidence)``, when
    given, adds measured figures to the cell. A claim without ``need`` is checked by
    ``compute()`` (the eigenvalues of Section 2.1), which returns ``(figure text,
    verdict, why)``.
    """

    where: str
    text: str
    definition: str
    need: Need | None = None
    metric: str | None = None
    verdict: Callable[[float, Evidence], tuple[str, str]] | None = None
    compute: Callable[[], tuple[str, str, str]] | None = None
    more: Callable[[Evidence], str] | None = None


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


def _below(limit: float, unit: str, basis_ok: Any, basis_no: Any):
    """Verdict: reproduced below ``limit``; each basis is a text or ``f(evidence)``."""
    def text(basis: Any, ev: Evidence) -> str:
        return basis(ev) if callable(basis) else basis

    def verdict(v: float, ev: Evidence) -> tuple[str, str]:
        if v < limit:
            return "reproduced", f"below {limit:g} {unit}; {text(basis_ok, ev)}".rstrip("; ")
        return "differs", f"not below {limit:g} {unit}; {text(basis_no, ev)}".rstrip("; ")
    return verdict


def _not_checkable(why: Any):
    return lambda v, ev: ("not checkable", why(ev) if callable(why) else why)


def _need(study: str, *parts: Mapping[str, float], stop: float) -> Need:
    values: dict[str, float] = {}
    for part in (ARM, SAMPLED, PYTHON) + parts:
        values.update(part)
    return Need({**values, "experiment.stop": stop}, study=study)


_NO_INTEGRAL = {"controller.integral": 0.0}
_EXACT, _PRINTED_ALPHA = {"controller.printed_alpha": 0.0}, {"controller.printed_alpha": 1.0}
_UNI = lambda offset: Need({**UNICYCLE, **PYTHON, "reference.offset_reading": offset,  # noqa: E731
                            "experiment.stop": STOP_NOMINAL}, study="unicycle-readings")
_PARETO = lambda R: _need("arm-pareto-R", OBSERVER, NOMINAL, R, _NO_INTEGRAL,  # noqa: E731
                                  stop=STOP_NOMINAL)
_SENS = lambda *parts: _need("arm-sensitivity", MISMATCH, TIGHT, *parts,  # noqa: E731
                             stop=STOP_MISMATCH)
_SENS_BASE = {**OBSERVER, **COULOMB, "plant.delta_l2": MISMATCH["plant.delta_l2"]}
# Every case of the sensitivity study: the paper's mismatch but for Delta l2, which one
# case of the study moves (erratum 5).
_SENS_ALL = lambda *parts: _need("arm-sensitivity", TIGHT, *parts, {  # noqa: E731
    k: v for k, v in MISMATCH.items() if k != "plant.delta_l2"}, stop=STOP_MISMATCH)
_MEASURED_SENS = {**MEASURED, **COULOMB, "controller.observer_substeps": 0.0,
                  "controller.observer_cubic": 0.0}
_COEF = lambda alpha: _need("arm-integral-coefficients", OBSERVER, MISMATCH, COULOMB,  # noqa: E731
                            TIGHT, INTEGRAL, alpha, stop=STOP_MISMATCH)
_CONV = lambda alpha: _need("arm-integral-convergence", OBSERVER, MISMATCH, COULOMB,  # noqa: E731
                            TIGHT, INTEGRAL, alpha, stop=STOP_CONVERGENCE)


def _literal_residual(ev: Evidence) -> str:
    from ..control.unicycle_residual import literal_residual

    p = ev.parameters
    res = literal_residual(p["controller.h"], p["controller.Q_11"], p["controller.Q_33"],
                           p["plant.d"], p["reference.v_ref"], p["reference.w_ref"])
    return ("erratum 7: the literal (29) moves the reference with G_bar (no d terms) while "
            "the plant (28) has them; the residual is the relative equilibrium of "
            f"docs/derivation.md section 9, {res.e_r:.4g} m at d = {p['plant.d']:g} "
            "(computed with R = 0)")


def _weights(ev: Evidence) -> tuple[float, float]:
    """(h^5 (Q1 + 4 Q2)/20, R ||M(q_ref)||^2) of the run's joint-1 weights, erratum 6."""
    from ..control.arm_model import ArmParameters, inertia

    p = ev.parameters
    h = p["controller.h"]
    a3 = h**5 / 20.0 * (p["controller.Q1_11"] + 4.0 * p["controller.Q2_11"])
    M = inertia((1.5, 1.5), ArmParameters())
    return a3, p["controller.R_11"] * float(np.linalg.norm(M, 2)) ** 2


def _printed_weights(ev: Evidence) -> str:
    a3, rm = _weights(ev)
    return (f"erratum 6: with the printed R the M R M term dominates P (R ||M||^2 = {rm:.2g} "
            f"against h^5 (Q1 + 4 Q2)/20 = {a3:.2g}, M at q_ref) and the law is a weak "
            "PD-like loop")


def _tight_weights(ev: Evidence) -> str:
    a3, rm = _weights(ev)
    return (f"only with R ||M||^2 << h^5 (Q1 + 4 Q2)/20 (erratum 6): here {rm:.2g} against "
            f"{a3:.2g}")


def _observer_bias(ev: Evidence) -> str:
    own = ev.run["metrics"].get("e2_ss", math.nan)
    measured = ev.metric(_SENS(_MEASURED_SENS, _NO_INTEGRAL), "e2_ss")
    text = ("a steady error remains, as the robustness analysis (S = {e1 != 0, e2 = 0}) "
            "predicts")
    if measured is not None and own > 0:
        text += (f"; {100 * (1 - measured / own):.0f} % of it is the observer's model bias "
                 f"(with measured velocities: {fmt(measured)} rad, the next row)")
    return text


def _poles(parameters: Mapping[str, float]):
    """The linearised integral loop at these run parameters (control/integral_loop.py)."""
    from ..control.integral_loop import linearised_poles
    from ..studies.core_backend import CoreSystem

    return linearised_poles(CoreSystem("arm-integral-tight").scenario_for(parameters))


def _pole_text(lam: complex) -> str:
    if abs(lam.imag) > 1e-9:
        return f"{lam.real:.4g} ± {abs(lam.imag):.4g}j 1/s"
    return f"{lam.real:.4g} 1/s (τ = {-1.0 / lam.real:.3g} s)"


def _fit(ev: Evidence) -> DecayFit | None:
    err = ev.q2_error()
    return None if err is None else decay_time_constant(*err)


def _convergence_more(ev: Evidence) -> str:
    final = ev.run["metrics"].get("e2_final", math.nan)
    text = f"; `e2_final` = {fmt(final)}"
    fit = _fit(ev)
    if fit is not None and fit.exponential:
        text += f"; τ = {fit.tau:.3g} s (fit)"
    return text


def _integral_20s(v: float, ev: Evidence) -> tuple[str, str]:
    if v < 1e-3:
        return "reproduced", "below 1 mrad within 20 s"
    tau = _measured_tau(ev)
    why = ["not below 1 mrad within the paper's 20 s: the integral loop is slow"
           + (f" (its error decays with τ = {tau:.3g} s, the 60 s row below: 20 s is "
              f"{STOP_MISMATCH / tau:.1f} τ)" if tau else "")]
    sens = [x for x in ev.metrics(_SENS_ALL(INTEGRAL), "e2_ss") if math.isfinite(x)]
    sharp = ev.metric(_SENS(INTEGRAL, {**OBSERVER, "plant.coulomb_width": 1e-3}), "e2_ss")
    if sens:
        why.append(f"no open modelling choice removes it (sensitivity table, integral on: "
                   f"`e2_ss` from {fmt(min(sens))} to {fmt(max(sens))} rad)")
    if sharp is not None:
        # Erratum 4: the smoothing of sign() is the project's; the paper's sign() is the
        # limit of a small width.
        why.append(f"a sharper Coulomb friction (width 1e-3 rad/s, nearer the paper's sign()) "
                   f"makes it {'larger' if sharp > v else 'smaller'}: {fmt(sharp)} rad")
    return "differs", "; ".join(why)


def _measured_tau(ev: Evidence) -> float | None:
    """τ fitted on the 60 s run with the same coefficients, when archived."""
    alpha = _PRINTED_ALPHA if ev.parameters.get("controller.printed_alpha") else _EXACT
    try:
        st, r = select_one(ev.studies, _CONV(alpha), "the 60 s run")
    except SelectionError:
        return None
    fit = _fit(Evidence(ev.studies, st, r, ev.read))
    return fit.tau if fit is not None and fit.exponential else None


def _printed_20s(v: float, ev: Evidence) -> tuple[str, str]:
    printed = _poles(ev.parameters).slowest()
    exact = _poles({**ev.parameters, "controller.printed_alpha": 0.0}).slowest()
    why = ("with the printed α_k (erratum 1), whose Q0 parts are twice the exact ones "
           f"(four times in α_3), the integral loop is faster (slowest linearised pole "
           f"{_pole_text(printed)} against {_pole_text(exact)} with the exact α_k): the "
           "paper's Fig. 8 (b) fits its printed coefficients")
    if v < 1e-3:
        return "reproduced", "below 1 mrad; " + why
    return "differs", "not below 1 mrad; " + why


def _converges(v: float, ev: Evidence) -> tuple[str, str]:
    if not (math.isfinite(v) and v < ev.parameters.get("experiment.stop", math.inf)):
        return "differs", "the error does not stay below 1 mrad within the run"
    poles = _poles(ev.parameters)
    q2 = poles.slowest(joint2=True)
    fit = _fit(ev)
    why = [f"converges: below 1 mrad from {v:.3g} s"
           + (f", after the paper's {STOP_MISMATCH:g} s" if v > STOP_MISMATCH else "")]
    if fit is not None and fit.exponential:
        why.append(f"exponentially, τ = {fit.tau:.3g} s (log-linear fit of max |e2| per 1 s "
                   f"for t in [{fit.t0:g}, {fit.t1:g}] s, within {100 * fit.max_residual:.1f} %)")
    elif fit is not None:
        why.append(f"not one exponential (fit residual {100 * fit.max_residual:.0f} %)")
    why.append(f"linearised loop (docs/derivation.md section 7): joint-2 mode {_pole_text(q2)}, "
               f"slowest {_pole_text(poles.slowest())}")
    return "reproduced", "; ".join(why)


def _pareto_verdict(v: float, ev: Evidence) -> tuple[str, str]:
    hi = ev.metric(_PARETO({"controller.R_11": 1e-6, "controller.R_22": 1e-6}), "e_rms")
    if hi is None:
        return "not checkable", "the run with R = 1e-6 is not in the archive"
    return (("reproduced", f"the error falls from {fmt(hi)} rad at R = 1e-6 to {fmt(v)} rad at "
             "R = 1e-14, at the price of the peak torque (Pareto plot)") if v < hi else
            ("differs", "the error does not fall with R"))


_R14 = {"controller.R_11": 1e-14, "controller.R_22": 1e-14}

CLAIMS: list[Claim] = [
    Claim("Sec. 2.1, r = 1", "closed-loop error eigenvalue -3/(2h)", "computed from the derived gains",
          compute=_eig_r1),
    Claim("Sec. 2.1, r = 2", "eigenvalues -5/(4h)(1 ± j sqrt(17/15))", "computed from the derived gains",
          compute=_eig_r2),
    Claim("Sec. 2.1", "error dynamics (8) stable only for r <= 4 (Routh)", "computed from (8)",
          compute=_routh),
    Claim("Sec. 3.1, Figs. 1-2", "“the mobile robot tracks the reference trajectory successfully”, "
          "(29) read literally", "e_r = ||(x, y) - (x_ref, y_ref)||, mean over the last 1 s of 3 s",
          _UNI(0.0), "e_r_final", _below(1e-3, "m", "", _literal_residual)),
    Claim("Sec. 3.1, Figs. 1-2", "“tracks the reference trajectory successfully”, reference read as "
          "the off-axis point of a reference unicycle", "e_r as above, mean over the last 1 s of 3 s",
          _UNI(1.0), "e_r_final",
          _below(1e-3, "m", "erratum 7, offset reading: Z_ref_dot = G(theta_ref) U_ref", "")),
    Claim("Sec. 3.2, Figs. 4-5", "“the state x(t) tracks tightly the reference”, printed weights "
          "(R = 1e-8 I2)", "RMS for t >= 0.5 s of ||q - q_ref|| (Euclidean norm over both joints), "
          "nominal arm, 3 s", _PARETO(PRINTED), "e_rms",
          _below(0.1 * DEG, "rad (0.1 degree)", "", _printed_weights)),
    Claim("Sec. 3.2, Figs. 4-5", "“tracks tightly”, tight R = 1e-12 I2 (the project's preset)",
          "RMS for t >= 0.5 s of ||q - q_ref||, both joints, nominal arm, 3 s",
          _PARETO(TIGHT), "e_rms", _below(0.1 * DEG, "rad (0.1 degree)", _tight_weights, "")),
    Claim("Sec. 3.2, Fig. 7", "torques “inside the saturation limits”, printed weights",
          "peak |tau| over both joints and the whole 3 s run, N m", _PARETO(PRINTED),
          "tau_peak", _not_checkable("the paper gives no limit (it cites Lee and Khalil, 1997; "
                                     "Spong et al., 1992); the figure is the peak to compare")),
    Claim("Sec. 3.2, Fig. 7", "torques “inside the saturation limits”, tight R",
          "peak |tau| over both joints and the whole 3 s run (observer transient included), N m",
          _PARETO(TIGHT), "tau_peak",
          _not_checkable("no limit given; the peak answers the initial error x(0) - x_ref(0) = "
                         "0.1 rad per joint, which the law sees only as the observer's estimate "
                         "(x_hat(0) = 0) converges, so it grows in proportion to theta (50 1/s, "
                         "not given in the paper; docs/derivation.md section 6)")),
    Claim("Sec. 3.2, Fig. 6", "Gauthier's observer converges from a non-zero initial estimation "
          "error (0.1 rad per joint)", "max over t in [2.5, 3] s of ||x - x_hat|| (q and q_dot, "
          "both joints), nominal arm, tight R, theta = 50 1/s", _PARETO(TIGHT),
          "obs_err", _below(1e-4, "(1e-3 of the initial error)", "what remains is the sampled "
                            "observer's discretisation floor (the line through two samples of "
                            "y, docs/derivation.md section 6), not a bias: the model is matched",
                            "")),
    Claim("Sec. 3.2, Fig. 8 (a)", "“the uncertainties induce a short steady-state error in q2” "
          "(no integral action)", "mean |q2 - q2_ref| over the last 2 s of 20 s, joint 2 alone, "
          "tight R, observer", _SENS(_SENS_BASE, _NO_INTEGRAL), "e2_ss",
          lambda v, ev: (("reproduced", _observer_bias(ev)) if v > 1e-3 else
                         ("differs", "no steady error above 1 mrad"))),
    Claim("Sec. 3.2, Fig. 8 (a)", "steady-state error without integral action, measured velocities "
          "instead of the observer", "mean |q2 - q2_ref| over the last 2 s of 20 s, joint 2",
          _SENS(_MEASURED_SENS, _NO_INTEGRAL), "e2_ss",
          _not_checkable("not in the paper: separates the observer's bias from the law's own "
                         "offset")),
    Claim("Sec. 2.3 and 3.2, Fig. 8 (b)", "with integral action “the tracking error converges "
          "towards the origin”, “uncertainties have no effect on the state tracking error”, "
          "exact α_k, in the paper's 20 s", "mean |q2 - q2_ref| over the last 2 s of 20 s, joint 2, "
          "tight R, Q0 = 1e4 I2, exact α_k", _COEF(_EXACT), "e2_ss", _integral_20s),
    Claim("Sec. 2.3 and 3.2, Fig. 8 (b)", "the same, the printed α_k of (23) (erratum 1), 20 s",
          "as above, printed α_k", _COEF(_PRINTED_ALPHA), "e2_ss", _printed_20s),
    Claim("Sec. 2.3 and 3.2, Fig. 8 (b)", "“the tracking error converges towards the origin”, "
          "exact α_k, given 60 s", "time after which |q2 - q2_ref| stays below 1 mrad, 60 s run; "
          "`e2_final`: mean |q2 - q2_ref| over the last 1 s", _CONV(_EXACT), "t_1mrad",
          _converges, more=_convergence_more),
    Claim("Sec. 2.3 and 3.2, Fig. 8 (b)", "the same, printed α_k, 60 s", "as above, printed α_k",
          _CONV(_PRINTED_ALPHA), "t_1mrad", _converges, more=_convergence_more),
    Claim("Sec. 4 and (18)", "“the boundedness can be made small by reducing the penalty on the "
          "control torque”", "RMS for t >= 0.5 s of ||q - q_ref||, nominal arm: R = 1e-14 against "
          "R = 1e-6", _PARETO(_R14), "e_rms", _pareto_verdict),
]


def _cell(text: str) -> str:
    """A table cell: a ``|`` of a norm would end the cell."""
    return str(text).replace("|", "\\|")


def claims_table(studies: Sequence[Any], read: Callable | None = None,
                 problems: list[str] | None = None) -> list[str]:
    """The markdown lines of the claims table (empty when no claim's study is archived).

    Parameters
    ----------
    studies : sequence of StudyIndex
    read : callable, optional
        ``read(path) -> (t, signals)`` in the figures' columns, for the figures a row
        measures from a run's signals (the decay time constant); without it they are
        left out.
    problems : list of str, optional
        Receives one line per row whose study is archived but whose run is not there,
        or is not the only candidate (the row says "not checked").
    """
    problems = problems if problems is not None else []
    names = {st.name for st in studies}
    if not names & {c.need.study for c in CLAIMS if c.need}:
        return []
    lines = ["| where | claim | measured | definition | run | verdict | why |",
             "|---|---|---|---|---|---|---|"]
    for c in CLAIMS:
        if c.compute is not None:
            figure, verdict, why = c.compute()
            lines.append(f"| {c.where} | {_cell(c.text)} | {_cell(figure)} | {_cell(c.definition)} "
                         f"| (computed) | **{verdict}** | {_cell(why)} |")
            continue
        assert c.need is not None and c.metric is not None
        if c.need.study not in names:
            lines.append(f"| {c.where} | {_cell(c.text)} | — | {_cell(c.definition)} | study "
                         f"`{c.need.study}` not archived | **not checked** | |")
            continue
        try:
            st, r = select_one(studies, c.need, f"claims table, {c.where}, `{c.metric}`")
        except SelectionError as exc:
            problems.append(str(exc))
            lines.append(f"| {c.where} | {_cell(c.text)} | — | {_cell(c.definition)} | "
                         f"{_cell(describe(c.need))}: no single run | **not checked** | |")
            continue
        ev = Evidence(studies, st, r, read, problems)
        v = r["metrics"].get(c.metric, float("nan"))
        verdict, why = c.verdict(v, ev) if c.verdict else ("not checkable", "")
        more = c.more(ev) if c.more else ""
        lines.append(f"| {c.where} | {_cell(c.text)} | `{c.metric}` = {fmt(v)}{_cell(more)} | "
                     f"{_cell(c.definition)} | {st.name} / [{r['id'][:10]}]({st.link(r)}) | "
                     f"**{verdict}** | {_cell(why)} |")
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


def sensitivity_table(st: Any, metrics: Sequence[str], runs: Sequence[Mapping[str, Any]],
                      bases: Mapping[float, Mapping[str, Any]], split: str) -> list[str]:
    """Per case of a one-at-a-time study: each metric and its change against the base case.

    ``runs`` are the study's runs to show, ``bases`` the base run per value of ``split``
    (``controller.integral``); a case is named by the parameters it sets beyond the
    study's fixed ones.
    """
    lines = ["| integral | case | " + " | ".join(f"`{m}` | change" for m in metrics) + " | run |",
             "|---|---|" + "---|---|" * len(metrics) + "---|"]
    for r in runs:
        p = st.parameters.get(r["id"], {})
        ref = next((b for k, b in bases.items() if _close(p.get(split), k)), None)
        case = ", ".join(f"{k} = {v}" for k, v in r["labels"].items() if k != split) or "base"
        cells = [fmt(p.get(split, float("nan"))), case]
        for m in metrics:
            v = r["metrics"].get(m, float("nan"))
            cells.append(fmt(v))
            if ref is None or ref["id"] == r["id"]:
                cells.append("—")
            else:
                b = ref["metrics"].get(m, float("nan"))
                cells.append(f"{(v - b) / b * 100:+.1f} %" if b else "—")
        cells.append(f"[{r['id'][:10]}]({st.link(r)})")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


# --- the report's section ----------------------------------------------------------------

#: The R sweep of the Pareto figure and table: both cases, no integral action, 3 s.
PARETO_CASES = {"nominal": NOMINAL, "mismatch (Section 3.2)": {**MISMATCH, **COULOMB}}


def _pareto_points(studies: Sequence[Any], problems: list[str]
                   ) -> dict[str, list[tuple[float, float, float, Any, Any]]]:
    """(R, tau_peak, e_rms, study, run) per case of ``arm-pareto-R``: every run of the
    study with the case's values and the stop time, one per R (several are a problem)."""
    pts: dict[str, list] = {}
    for case, values in PARETO_CASES.items():
        need = _need("arm-pareto-R", OBSERVER, values, _NO_INTEGRAL, stop=STOP_NOMINAL)
        by_R: dict[float, list] = {}
        for st, r in select_all(studies, need):
            p = st.parameters[r["id"]]
            if not _close(p.get("controller.R_11"), p.get("controller.R_22", math.nan)):
                continue  # not a point of the sweep of R = R_11 = R_22
            by_R.setdefault(p["controller.R_11"], []).append((st, r))
        for R, hits in sorted(by_R.items()):
            if len(hits) > 1:
                problems.append(f"Pareto table: {len(hits)} different runs of {describe(need)} "
                                f"have R = {R:g}: " + ", ".join(r["id"][:10] for _, r in hits))
                continue
            st, r = hits[0]
            pts.setdefault(case, []).append((R, r["metrics"]["tau_peak"], r["metrics"]["e_rms"],
                                             st, r))
    return pts


def _sensitivity(studies: Sequence[Any], problems: list[str]) -> list[str]:
    """The sensitivity table: the runs of ``arm-sensitivity`` at its 20 s with the
    mismatch, tight R and the Python implementation, and the base case per integral
    setting (exactly one each)."""
    need = _SENS_ALL()
    runs = select_all(studies, need)
    if not runs:
        return []
    st = runs[0][0]
    bases = {}
    for integral in (0.0, 1.0):
        base = _SENS(_SENS_BASE, {"controller.integral": integral})
        try:
            bases[integral] = select_one(studies, base, "sensitivity table, base case")[1]
        except SelectionError as exc:
            problems.append(str(exc))
    mine = [r for s2, r in runs if s2 is st]
    return sensitivity_table(st, ["e2_ss", "e_ss", "obs_err", "tau_max"], mine, bases,
                             "controller.integral")


def section(studies: Sequence[Any], out, read, figure_cls,
            problems: list[str] | None = None) -> tuple[list[str], list[Any]]:
    """The markdown of "The paper, claim by claim" and the figures it drew into ``out``.

    ``read(path) -> (t, signals)`` reads a run file in the figures' columns;
    ``figure_cls(file, caption, runs)`` makes the report's figure records; ``problems``
    receives every selection that found no run or several in an archived study.
    """
    from . import plots

    problems = problems if problems is not None else []
    md: list[str] = []
    figs: list[Any] = []
    table = claims_table(studies, read, problems)
    if table:
        md += ["## The paper, claim by claim", "",
               "Each claim of Sections 2-3 with the figure measured for it, its definition "
               "(Euclidean norm over both joints, or one joint, and the time window), the run "
               "it comes from (by its full parameters, the stop time included), and a "
               "verdict. Thresholds are fixed physical statements (1 mm for “tracks”, "
               "0.1 degree for “tight”, 1 mrad for “no offset”), not fitted to the runs; the "
               "numbers are those of the studies' `summary.csv`, to 4 significant digits, "
               "and τ is fitted to the run's archived error.", ""] + table + [""]
    readings = {}
    for label, offset in (("(29) literal: Z_ref_dot = G_bar U_ref", 0.0),
                          ("offset: Z_ref_dot = G(theta_ref) U_ref", 1.0)):
        if select_all(studies, _UNI(offset)):
            try:
                readings[label] = select_one(studies, _UNI(offset), "Figs. 1-3, both readings")
            except SelectionError as exc:
                problems.append(str(exc))
    if len(readings) == 2:
        sig = {k: read(st.file(r)) for k, (st, r) in readings.items()}
        name = "claims_unicycle_readings.png"
        plots.save(unicycle_readings_figure(sig), out / name, tight=False)
        figs.append(figure_cls(name, "Figs. 1-3 for both readings of the reference (29): the "
                               "literal reading leaves a constant residual, the offset reading "
                               "none (erratum 7, docs/derivation.md section 9).", []))
        md += [f"![{figs[-1].caption}]({name})", "",
               f"*{figs[-1].caption}* Runs: " + "; ".join(
                   f"{st.name} / [{r['id'][:10]}]({st.link(r)})" for st, r in readings.values())
               + ".", ""]
    pts = _pareto_points(studies, problems)
    if pts:
        name = "claims_pareto_R.png"
        fig = pareto_figure({k: [x[:3] for x in v] for k, v in pts.items()},
                            {1e-8: "printed R", 1e-12: "tight preset"},
                            "peak |tau| over both joints, whole run [N m]",
                            "RMS of ||q - q_ref|| for t >= 0.5 s [rad]",
                            "arm-pareto-R: tracking error against peak torque, R = 1e-14 ... 1e-6")
        plots.save(fig, out / name, tight=False)
        figs.append(figure_cls(name, "Tracking error against peak torque over the R sweep, "
                               "nominal and mismatched arm, 3 s; the printed R and the tight "
                               "preset circled.", []))
        md += [f"![{figs[-1].caption}]({name})", "", f"*{figs[-1].caption}*", "",
               "| case | R | `tau_peak` [N m] | `e_rms` [rad] | run |", "|---|---|---|---|---|"]
        for case, ps in pts.items():
            md += [f"| {case} | {R:.0e} | {fmt(x)} | {fmt(y)} | [{r['id'][:10]}]({st.link(r)}) |"
                   for R, x, y, st, r in ps]
        md += [""]
    table = _sensitivity(studies, problems)
    if table:
        md += ["### How much the open modelling choices move the mismatch figures", "",
               "One choice at a time against the project's base (Coulomb width 0.01 rad/s, "
               "lc2 moved by Delta l2 / 2, one RK4 step of the observer per sample with the "
               "line through two measurements), 20 s; change in per cent of the base case "
               "with the same integral setting.", ""]
        md += table + [""]
    return md, figs

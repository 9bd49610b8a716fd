"""The claims table and its figures (issues 16 and 19), from core twins of the shipped studies.

The shipped studies that feed the claims table run on the core backend (same parameter
names) for as long as the shipped ones (the table takes each run by its full identity,
the stop time included: 3 s, 20 s, 60 s), with the designs cut to the cases the table
and its figures need, into one archive; the report's claims table must quote exactly
the numbers of the studies' summary.csv.
"""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
import yaml

from taylor_npc.archive.runs import read_run
from taylor_npc.report import claims
from taylor_npc.report import document as report
from taylor_npc.studies.runner import run_study
from taylor_npc.studies.schema import load_study

STUDIES = Path(__file__).resolve().parents[2] / "studies"
# The archive holds two 60 s and eight 20 s runs of the core: about 40 s on two cores.
# One xdist worker runs this module, so that its module-scoped fixture is built once (a
# second `pytestmark = ...` line used to replace the group mark: it was built twice).
pytestmark = [pytest.mark.xdist_group("claims"), pytest.mark.slow]
ARM = {"backend": "core", "preset": "arm-nominal-tight"}
_R = [1.0e-14, 1.0e-12, 1.0e-8, 1.0e-6]
TWINS = {
    "unicycle-readings.yaml": ({"backend": "core", "preset": "unicycle"}, None),
    "arm-pareto-R.yaml": (ARM, {"product": [
        {"grid": {"mismatch": ["nominal", "paper"]}},
        {"zip": {"controller.R_11": _R, "controller.R_22": _R}}]}),
    "arm-sensitivity.yaml": (ARM, {"product": [{"grid": {"controller.integral": [0, 1]}},
                                               {"list": [{}, {"plant.coulomb_width": 1.0e-3},
                                                         {"controller.observer": 0}]}]}),
    "arm-integral-coefficients.yaml": (ARM, None),
    "arm-integral-convergence.yaml": (ARM, None),
}


@pytest.fixture(scope="module")
def archive(tmp_path_factory):
    root = tmp_path_factory.mktemp("claims")
    for name, (system, design) in TWINS.items():
        doc = yaml.safe_load((STUDIES / name).read_text())
        doc["system"] = system
        if design is not None:
            doc["design"] = design
        path = root / name
        path.write_text(yaml.safe_dump(doc))
        res = run_study(load_study(path), root / doc["study"], workers=2, stream=None)
        assert all(r["status"] == "ok" for r in res.runs), [r["error"] for r in res.runs]
    skipped: list[str] = []
    report.build_report(root, skipped=skipped)
    assert skipped == []
    return root


def _summary(root: Path, study: str) -> dict[str, dict[str, str]]:
    with open(root / study / "summary.csv", newline="") as f:
        return {row["run_id"]: row for row in csv.DictReader(f)}


def test_claims_table_quotes_summary_csv(archive):
    md = (archive / "report.md").read_text()
    section = md.split("## The paper, claim by claim", 1)[1].split("\n## ", 1)[0]
    rows = [ln for ln in section.splitlines() if ln.startswith("| Sec.")]
    assert len(rows) >= 17
    checked = 0
    for row in rows:
        m = re.search(r"`(\w+)` = ([^ |;]+)[^|]* \|.*\]\(([\w-]+)/runs/(\w+)\.mcap\)", row)
        if m is None:
            assert "(computed)" in row, row
            assert "**reproduced**" in row, row  # eigenvalues and Routh, derived from the cost
            continue
        metric, printed, study, run_id = m.groups()
        want = float(_summary(archive, study)[run_id][metric])
        assert printed == f"{want:.4g}", (row, want)
        assert re.search(r"\*\*(reproduced|differs|not checkable)\*\*", row)
        checked += 1
    assert checked >= 14


def test_literal_reading_differs_offset_reading_reproduces(archive):
    md = (archive / "report.md").read_text()
    lit = next(ln for ln in md.splitlines() if "read literally" in ln)
    off = next(ln for ln in md.splitlines() if "off-axis point of a reference unicycle" in ln
               and ln.startswith("| Sec."))
    assert "**differs**" in lit and "**reproduced**" in off


def test_pareto_table_quotes_summary_csv(archive):
    md = (archive / "report.md").read_text()
    rows = re.findall(r"^\| (nominal|mismatch \(Section 3\.2\)) \| (\S+) \| (\S+) \| (\S+) \| \[",
                      md, re.M)
    assert len(rows) == 2 * len(_R)
    summary = _summary(archive, "arm-pareto-R").values()
    for case, R, tau, e in rows:
        hit = [s for s in summary if f"{float(s['controller.R_11']):.0e}" == R
               and (float(s["plant.delta_m2"]) > 0) == case.startswith("mismatch")]
        assert len(hit) == 1
        assert tau == f"{float(hit[0]['tau_peak']):.4g}" and e == f"{float(hit[0]['e_rms']):.4g}"


def test_sensitivity_table_has_every_case(archive):
    md = (archive / "report.md").read_text()
    section = md.split("### How much the open modelling choices", 1)[1].split("\n## ", 1)[0]
    rows = [ln for ln in section.splitlines() if re.match(r"^\| [01] \|", ln)]
    assert len(rows) == 6
    assert sum("| base |" in r for r in rows) == 2


@pytest.mark.parametrize("name", ["claims_unicycle_readings.png", "claims_pareto_R.png"])
def test_claims_figures_are_drawn(archive, name):
    pixels = matplotlib.image.imread(archive / name)
    assert pixels.shape[0] > 300 and pixels.shape[1] > 300
    assert pixels[..., :3].std() > 0.05  # not a blank canvas


def _row(md: str, text: str) -> str:
    return next(ln for ln in md.splitlines() if ln.startswith("| Sec.") and text in ln)


def test_the_integral_action_rows_quote_the_60_s_runs_and_their_fitted_time_constant(archive):
    """The 60 s row's τ is the fit of the archived error, and agrees with the linearised
    loop's joint-2 mode (a different computation: the Jacobian of the loop's equations
    at its equilibrium) to 2 %; the 20 s row's reason quotes the same τ."""
    md = (archive / "report.md").read_text()
    row = _row(md, "exact α_k, given 60 s")
    assert "**reproduced**" in row
    run_id = re.search(r"arm-integral-convergence/runs/(\w+)\.mcap", row).group(1)
    back = read_run(archive / "arm-integral-convergence" / "runs" / f"{run_id}.mcap")
    assert back.t[-1] == pytest.approx(60.0)
    e2 = back.signals["plant.q2"] - back.signals["reference.q_ref2"]
    fit = claims.decay_time_constant(back.t, e2)
    assert fit.exponential and f"τ = {fit.tau:.3g} s (fit)" in row
    lam = float(re.search(r"joint-2 mode (-[\d.]+) 1/s", row).group(1))
    assert -1.0 / lam == pytest.approx(fit.tau, rel=0.02)
    below = np.nonzero(np.abs(e2) > 1e-3)[0][-1] + 1  # t_1mrad from the signal itself
    assert f"`t_1mrad` = {back.t[below]:.4g}" in row
    twenty = _row(md, "exact α_k, in the paper's 20 s")
    assert "**differs**" in twenty and f"τ = {fit.tau:.3g} s" in twenty
    # the reason matches the sensitivity table: a sharper sign() makes it larger
    assert "makes it larger" in twenty
    assert "**reproduced**" in _row(md, "printed α_k of (23) (erratum 1), 20 s")
    assert "**reproduced**" in _row(md, "the same, printed α_k, 60 s")


def test_decay_time_constant_recovers_a_known_decay():
    """An exponential with a slow modulation and a floor below the fitted levels."""
    t = np.arange(0.0, 60.0, 1e-3)
    e = 0.05 * np.exp(-t / 4.2) * (1.0 + 0.2 * np.cos(2 * np.pi * t / 0.37)) + 1e-9
    fit = claims.decay_time_constant(t, e)
    assert fit.exponential and fit.tau == pytest.approx(4.2, rel=1e-3)
    assert fit.t0 >= 5.0 and 0.05 * math.exp(-(fit.t1 - 0.5) / 4.2) * 1.2 >= 1e-5
    two = 0.01 * np.exp(-t / 2.0) + 0.01 * np.exp(-t / 8.0) * np.cos(t / 3.0)
    assert not claims.decay_time_constant(t, two).exponential  # not one exponential

"""The claims table and its figures (issue 16), from short core twins of the shipped studies.

The shipped studies unicycle-readings, arm-pareto-R and arm-sensitivity run on the core
backend (same parameter names), shortened to well under a second each, into one archive;
the report's claims table must quote exactly the numbers of the studies' summary.csv.
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

import matplotlib.image
import pytest
import yaml

from taylor_npc.report import document as report
from taylor_npc.studies.runner import run_study
from taylor_npc.studies.schema import load_study

# one xdist worker runs this module: its module-scoped fixture is built once
pytestmark = pytest.mark.xdist_group("claims")

STUDIES = Path(__file__).resolve().parents[2] / "studies"
TWINS = {"unicycle-readings.yaml": ({"backend": "core", "preset": "unicycle"}, 3.0),
         "arm-pareto-R.yaml": ({"backend": "core", "preset": "arm-nominal-tight"}, 0.3),
         "arm-sensitivity.yaml": ({"backend": "core", "preset": "arm-nominal-tight"}, 0.3)}


@pytest.fixture(scope="module")
def archive(tmp_path_factory):
    root = tmp_path_factory.mktemp("claims")
    for name, (system, stop) in TWINS.items():
        doc = yaml.safe_load((STUDIES / name).read_text())
        doc["system"] = system
        doc["parameters"] = {**doc.get("parameters", {}), "experiment.stop": stop}
        # A metric window that starts after the shortened run is refused at validation
        # (issue 13): those metrics are taken over the whole short run instead.
        for m in (doc.get("metrics") or {}).values():
            if "window" in m and m["window"][0] >= stop:
                del m["window"]
        path = root / name
        path.write_text(yaml.safe_dump(doc))
        res = run_study(load_study(path), root / doc["study"], workers=1, stream=None)
        assert all(r["status"] == "ok" for r in res.runs), [r["error"] for r in res.runs]
    report.build_report(root)
    return root


def _summary(root: Path, study: str) -> dict[str, dict[str, str]]:
    with open(root / study / "summary.csv", newline="") as f:
        return {row["run_id"]: row for row in csv.DictReader(f)}


def test_claims_table_quotes_summary_csv(archive):
    md = (archive / "report.md").read_text()
    section = md.split("## The paper, claim by claim", 1)[1].split("\n## ", 1)[0]
    rows = [ln for ln in section.splitlines() if ln.startswith("| Sec.")]
    assert len(rows) >= 12
    checked = 0
    for row in rows:
        m = re.search(r"`(\w+)` = ([^ |]+) \|.*\]\(([\w-]+)/runs/(\w+)\.mcap\)", row)
        if m is None:
            assert "(computed)" in row, row
            assert "**reproduced**" in row, row  # eigenvalues and Routh, derived from the cost
            continue
        metric, printed, study, run_id = m.groups()
        want = float(_summary(archive, study)[run_id][metric])
        assert printed == f"{want:.4g}", (row, want)
        assert re.search(r"\*\*(reproduced|differs|not checkable)\*\*", row)
        checked += 1
    assert checked >= 9


def test_literal_reading_differs_offset_reading_reproduces(archive):
    md = (archive / "report.md").read_text()
    lit = next(ln for ln in md.splitlines() if "read literally" in ln)
    off = next(ln for ln in md.splitlines() if "off-axis point of a reference unicycle" in ln
               and ln.startswith("| Sec."))
    assert "**differs**" in lit and "**reproduced**" in off


def test_pareto_table_quotes_summary_csv(archive):
    md = (archive / "report.md").read_text()
    rows = re.findall(r"^\| (nominal|mismatch \(Section 3\.2\)) \| (\S+) \| (\S+) \| (\S+) \|$", md, re.M)
    assert len(rows) == 18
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
    assert len(rows) == 12
    assert sum("| base |" in r for r in rows) == 2


@pytest.mark.parametrize("name", ["claims_unicycle_readings.png", "claims_pareto_R.png"])
def test_claims_figures_are_drawn(archive, name):
    pixels = matplotlib.image.imread(archive / name)
    assert pixels.shape[0] > 300 and pixels.shape[1] > 300
    assert pixels[..., :3].std() > 0.05  # not a blank canvas

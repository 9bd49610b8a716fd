"""The shipped tuning studies (studies/tuning/) and the report of an optimisation: each
validates on the co-simulated system and unchanged on the core; shortened on the core,
one objective and two run end to end, and the report draws their history, importances,
front or trade-off and the best run beside the baselines, with the comparison in words;
optuna-dashboard reads the same journal."""

from __future__ import annotations

import io
import json
import re
from pathlib import Path

import matplotlib.image
import pytest
import yaml

from taylor_npc.report.document import build_report
from taylor_npc.studies.runner import run_study
from taylor_npc.studies.schema import load_study

pytestmark = pytest.mark.xdist_group("optimize-report")  # its module fixture

TUNING = Path(__file__).resolve().parents[2] / "studies" / "tuning"
CORE = {"../systems/arm.yaml": {"backend": "core", "preset": "arm-nominal-tight"},
        "../systems/unicycle.yaml": {"backend": "core", "preset": "unicycle"}}
SHIPPED = ["arm-integral.yaml", "arm-tradeoff.yaml", "unicycle-literal.yaml",
           "unicycle-offset.yaml"]


def core_twin(name: str, tmp: Path, stop: float | None = None, **optimize) -> Path:
    """The shipped study on the core backend, its stop time and ``optimize`` keys
    overridden."""
    doc = yaml.safe_load((TUNING / name).read_text())
    doc["system"] = CORE[doc["system"]]
    doc["design"]["optimize"].update(optimize)
    if stop is not None:
        doc.setdefault("parameters", {})["experiment.stop"] = stop
    p = tmp / name
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def test_the_shipped_tuning_studies_are_listed():
    assert sorted(p.name for p in TUNING.glob("*.yaml")) == SHIPPED


@pytest.mark.parametrize("name", SHIPPED)
def test_a_shipped_tuning_study_validates_on_cosim_and_core(name, fmus, monkeypatch, tmp_path):
    monkeypatch.setenv("TAYLOR_NPC_FMU_DIR", str(next(iter(fmus.values())).parent))
    s = load_study(TUNING / name)
    assert s.system.identity()["backend"] == "cosim" and s.description
    body = s.design["optimize"]
    assert 20 <= body["trials"] <= 50  # sane for a user's machine (docs/studies.md)
    twin = load_study(core_twin(name, tmp_path))
    assert twin.design == s.design and twin.parameters == s.parameters
    # The paper's printed weights are a baseline of every one.
    printed = next(iter(body["baselines"].values()))
    assert printed.get("R") in (1e-8, 1e-7)


@pytest.fixture(scope="module")
def archive(tmp_path_factory):
    """Two shipped studies, shortened, on the core: one objective, and two."""
    tmp = tmp_path_factory.mktemp("tuning")
    one = load_study(core_twin("arm-integral.yaml", tmp, stop=2.5, trials=8, batch=4,
                               sampler={"name": "tpe", "startup_trials": 4}))
    two = load_study(core_twin("arm-tradeoff.yaml", tmp, stop=1.0, trials=12, batch=4,
                               sampler={"name": "nsga2", "population": 4}))
    out = tmp / "results"
    run_study(one, out / "one", workers=2, stream=None)
    run_study(two, out / "two", workers=2, stream=None)
    skipped: list[str] = []
    report = build_report(out, skipped=skipped)
    return out, report, skipped


def test_the_report_of_an_optimisation(archive):
    out, report, skipped = archive
    assert skipped == []
    md = report.read_text()
    rec1 = json.loads((out / "one" / "optimization.json").read_text())
    rec2 = json.loads((out / "two" / "optimization.json").read_text())
    # One objective: the best against each baseline, by how much, at what torque.
    (best,) = rec1["best"]
    b = rec1["trials"][best]
    assert b["feasible"] and b["metrics"]["tau_max"] <= 1000
    printed = rec1["trials"][rec1["baselines"]["printed"]]
    assert printed["params"] == {"R": 1e-8, "Q0": 1e4, "controller.theta": 50}
    line = next(ln for ln in md.splitlines() if ln.startswith("* Against baseline *printed*"))
    assert f"`e_ss` {printed['metrics']['e_ss']:.4g} → {b['metrics']['e_ss']:.4g}" in line
    assert f"`tau_max` {b['metrics']['tau_max']:.4g} against {printed['metrics']['tau_max']:.4g}" in line
    beats = b["metrics"]["e_ss"] < printed["metrics"]["e_ss"]
    assert (" beats it" in line) == beats
    # Two objectives: the front is the non-dominated feasible trials, and the text says
    # how many of them dominate each baseline.
    # (A run drawn twice, as NSGA-II's children may be, is one point: its first trial.)
    done = [t for t in rec2["trials"] if t["state"] == "COMPLETE"]
    firsts = {}
    for t in done:
        firsts.setdefault(t["run_id"], t)
    v = {t["number"]: tuple(t["values"]) for t in firsts.values()}
    front = sorted(n for n in v if not any(all(x <= y for x, y in zip(v[m], v[n])) and v[m] != v[n]
                                          for m in v))
    assert rec2["best"] == front and len(front) >= 2
    assert "front trials dominate it" in md
    # Every figure exists, is a PNG matplotlib reads back, and each is linked.
    names = ["tuning_tune-arm-integral_history.png", "tuning_tune-arm-integral_importance.png",
             "tuning_tune-arm-integral_tradeoff.png", "tuning_tune-arm-integral_best.png",
             "tuning_tune-arm-tradeoff_history.png", "tuning_tune-arm-tradeoff_pareto.png",
             "tuning_tune-arm-tradeoff_best.png"]
    for name in names:
        img = matplotlib.image.imread(out / name)
        assert img.shape[0] > 300 and img.shape[1] > 500 and img.std() > 0.05
        assert f"]({name})" in md
    # Every run link of the report points at a run file.
    links = re.findall(r"\]\(([^)]+\.mcap)\)", md)
    assert links and all((out / ln).is_file() for ln in links)
    assert "optuna-dashboard one/optuna.journal" in md


def test_optuna_dashboard_reads_the_journal(archive):
    dashboard = pytest.importorskip("optuna_dashboard")
    from wsgiref.util import setup_testing_defaults

    out, _, _ = archive
    app = dashboard.wsgi(str(out / "one" / "optuna.journal"))
    env: dict = {"PATH_INFO": "/api/studies", "REQUEST_METHOD": "GET"}
    setup_testing_defaults(env)
    env["wsgi.input"] = io.BytesIO(b"")
    status = []
    body = b"".join(app(env, lambda s, h, *a: status.append(s)))
    assert status == ["200 OK"]
    (study,) = json.loads(body)["study_summaries"]
    rec = json.loads((out / "one" / "optimization.json").read_text())
    assert study["study_name"] == rec["optuna_study"]
    assert study["directions"] == ["minimize"]

"""The report: a small archive of short core runs in, figures, report.md and layouts out.

The archive has four studies, as the shipped ones are laid out: the unicycle; the
nominal arm over R (printed and tight) x theta; the arm under mismatch without
integral action and with it, exact and printed alpha_k, plus the first case cut to 3 s
and one case sampled too slowly to be stable, which fails; and a Latin hypercube over
theta and h. The runs last as long as the paper's figures need (3 s; 20 s under
mismatch), the hypercube's 0.2 s.
"""

from __future__ import annotations

import csv
import json
import math
import re
import struct
from pathlib import Path

import numpy as np
import pytest
import yaml

from taylor_npc import cli
from taylor_npc.report import document as report
from taylor_npc.report import signals as signal_map
from taylor_npc.report import sweeps as sweep_plots
from taylor_npc.studies.runner import run_study
from taylor_npc.studies.schema import load_study

# one xdist worker runs this module: its module-scoped fixture is built once
pytestmark = pytest.mark.xdist_group("report")

def _names() -> dict[str, str]:
    """Parameter and signal names of the core backend: the systems' ``component.variable``
    names, or the older flat ones (then the signals' older names too)."""
    from taylor_npc.studies.core_backend import CoreSystem

    params = CoreSystem("arm-nominal-printed").parameters()
    signals = set(CoreSystem("arm-nominal-printed").signal_names())
    fmu = "controller.h" in params
    n = {k: (v[0] if fmu else k) for k, v in signal_map.LEGACY_PARAMETERS.items()}
    n["R2"] = "controller.R_22" if fmu else None
    n["ref1"], n["ref2"] = (("reference.q_ref1", "reference.q_ref2")
                            if "reference.q_ref1" in signals else
                            ("reference.q1_ref", "reference.q2_ref"))
    return n


def _studies() -> dict[str, dict]:
    n = _names()
    # The paper's figures take their runs by full identity, the stop time included:
    # 3 s for the unicycle and the nominal arm, 20 s for Fig. 8 (report/needs.py).
    stop = {n["t_final"]: 3.0}
    R = [1.0e-8, 1.0e-12]
    r_design = {"zip": {n["R"]: R, n["R2"]: R}} if n["R2"] else {"grid": {n["R"]: R}}
    return {
        "unicycle": {"study": "uni", "system": {"backend": "core", "preset": "unicycle"},
                     "parameters": stop, "design": {"list": [{n["d"]: 0.5}]},
                     "metrics": {"v_max": {"type": "max_control", "signals": ["controller.v"]}}},
        "nominal": {
            "study": "nominal", "description": "printed and tight R, two observer gains",
            "system": {"backend": "core", "preset": "arm-nominal-printed"}, "parameters": stop,
            "design": {"product": [r_design, {"grid": {n["theta"]: [50, 20]}}]},
            "metrics": {
                "e_rms": {"type": "rms_error", "signals": ["plant.q1", "plant.q2"],
                          "references": [n["ref1"], n["ref2"]], "description": "RMS error, rad"},
                "tau_max": {"type": "max_control",
                            "signals": ["controller.tau1", "controller.tau2"]}}},
        "sampled": {
            "study": "sampled", "system": {"backend": "core", "preset": "arm-nominal-tight"},
            "parameters": {n["t_final"]: 0.2},
            "design": {"lhs": {"n": 5, "seed": 1, "parameters": {
                n["theta"]: {"low": 20, "high": 80}, n["h"]: {"low": 0.01, "high": 0.03}}}},
            "metrics": {"tau_max": {"type": "max_control",
                                    "signals": ["controller.tau1", "controller.tau2"]}}},
        "mismatch": {
            # the last case is sampled too slowly to be stable: it fails; the second is
            # the first one cut to 3 s, which Fig. 8 must not take
            "study": "mismatch", "system": {"backend": "core", "preset": "arm-mismatch-tight"},
            "parameters": {n["t_final"]: 20.0},
            "design": {"list": [{n["integral"]: 0},
                                {n["integral"]: 0, n["t_final"]: 3.0},
                                {n["integral"]: 1, n["printed_alpha"]: 0},
                                {n["integral"]: 1, n["printed_alpha"]: 1},
                                {n["integral"]: 1, n["printed_alpha"]: 0, n["Ts"]: 0.05}]},
            "metrics": {"e2_ss": {"type": "steady_state_error", "signals": ["plant.q2"],
                                  "references": [n["ref2"]], "tail": 0.1}}},
    }


def _slug(key: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", key)


PAPER = ["fig1_unicycle_path.png", "fig2_unicycle_error.png", "fig3_unicycle_inputs.png",
         "fig4_arm_positions.png", "fig5_arm_velocities.png", "fig6_observer_error.png",
         "fig7_torques.png", "fig8_mismatch.png"]
COMPARE = ["compare_arm_weights.png", "compare_integral_coefficients.png"]
_N = _names()
SWEEPS = [f"sweep_nominal_{_slug(_N['R'])}.png", f"sweep_nominal_{_slug(_N['theta'])}.png",
          "heatmap_nominal.png", "scatter_sampled.png"] + [
              f"sweep_{st}_{_slug(_N[k])}.png" for st, ks in (
                  ("mismatch", ("integral", "printed_alpha", "Ts")), ("sampled", ("theta", "h")))
              for k in ks]


@pytest.fixture(scope="module")
def archive_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    for name, study in _studies().items():
        f = root / f"{name}.yaml"
        f.write_text(yaml.safe_dump(study, sort_keys=False), encoding="utf-8")
        run_study(load_study(f), root / "out" / name, workers=2, stream=None)
    out = root / "out"
    assert cli.main(["report", str(out)]) == 0
    return out


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", path
    assert data[12:16] == b"IHDR" and data.endswith(b"IEND\xaeB`\x82"), path
    return struct.unpack(">II", data[16:24])


def test_the_archive_has_a_failed_run(archive_dir):
    rows = list(csv.DictReader(open(archive_dir / "mismatch" / "summary.csv")))
    assert [r["status"] for r in rows].count("failed") == 1


@pytest.mark.parametrize("name", PAPER + COMPARE + SWEEPS)
def test_each_expected_figure_is_a_valid_png(archive_dir, name):
    import matplotlib.image

    w, h = png_size(archive_dir / name)
    assert w >= 400 and h >= 300
    pixels = matplotlib.image.imread(archive_dir / name)
    assert pixels.shape[:2] == (h, w)
    assert pixels[..., :3].std() > 0.05  # not a blank canvas


def test_report_md_shows_every_figure_and_names_the_runs_used(archive_dir):
    md = (archive_dir / "report.md").read_text()
    shown = set(re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md))
    assert shown == {p.name for p in archive_dir.glob("*.png")}
    assert set(PAPER + COMPARE + SWEEPS) <= shown
    assert "Not drawn" not in md
    for link in re.findall(r"\]\(([^)]+\.mcap)\)", md):
        assert (archive_dir / link).is_file(), link


def _md_tables(md: str) -> dict[str, list[dict[str, str]]]:
    """Study name -> rows of the table under its ``### name`` heading."""
    tables, study, header = {}, None, None
    for line in md.splitlines():
        if line.startswith("### "):
            study, header = line[4:].strip(), None
        elif study and line.startswith("|") and not line.startswith("|---"):
            cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]
            if header is None:
                header = cells
            else:
                tables.setdefault(study, []).append(dict(zip(header, cells)))
    return tables


def test_numbers_in_report_md_equal_those_in_summary_csv(archive_dir):
    tables = _md_tables((archive_dir / "report.md").read_text())
    assert set(tables) == {"uni", "nominal", "mismatch", "sampled"}
    checked = 0
    for folder, study in (("unicycle", "uni"), ("nominal", "nominal"), ("mismatch", "mismatch"),
                          ("sampled", "sampled")):
        csv_rows = list(csv.DictReader(open(archive_dir / folder / "summary.csv")))
        md_rows = tables[study]
        assert len(md_rows) == len(csv_rows)
        for md_row, csv_row in zip(md_rows, csv_rows):
            run = re.match(r"\[(\w+)\]", md_row["run_id"]).group(1)
            assert csv_row["run_id"].startswith(run)
            for col, cell in md_row.items():
                if col == "run_id":
                    continue
                value = csv_row[col]
                try:
                    expected = float(value)
                except ValueError:
                    assert cell == value, (col, cell, value)
                    continue
                # report.md rounds to 4 significant digits
                assert float(cell) == float(f"{expected:.4g}") or (
                    math.isnan(expected) and cell == "nan"), (col, cell, value)
                checked += 1
    assert checked >= 20


def test_fig8_takes_the_20_s_runs_as_read_back_from_the_archive(archive_dir):
    """Fig. 8 cites its runs; each, read back from its file, lasts 20 s, although a 3 s
    run of the same case is in the same study."""
    from taylor_npc.archive.runs import read_run

    md = (archive_dir / "report.md").read_text()
    caption = next(ln for ln in md.splitlines() if ln.startswith("*Fig. 8"))
    files = re.findall(r"\]\(([^)]+\.mcap)\)", caption)
    assert len(files) == 3
    for f in files:
        assert read_run(archive_dir / f).t[-1] == pytest.approx(20.0)
    rows = list(csv.DictReader(open(archive_dir / "mismatch" / "summary.csv")))
    assert sorted(float(r[_N["t_final"]]) for r in rows) == [3.0, 20.0, 20.0, 20.0, 20.0]


def test_two_different_runs_for_one_figure_are_a_problem_not_a_guess(tmp_path, capsys):
    """Two nominal 3 s runs that differ in a parameter Figs. 4-7 do not name (the plant's
    rtol): the report draws neither, says why, and exits 1."""
    n = _names()
    for name, rtol in (("a", 1e-8), ("b", 1e-9)):
        study = {"study": name, "system": {"backend": "core", "preset": "arm-nominal-tight"},
                 "parameters": {n["t_final"]: 3.0, "plant.rtol": rtol}, "design": {"list": [{}]},
                 "metrics": {"e_rms": {"type": "rms_error", "signals": ["plant.q1"],
                                       "references": [n["ref1"]]}}}
        f = tmp_path / f"{name}.yaml"
        f.write_text(yaml.safe_dump(study), encoding="utf-8")
        run_study(load_study(f), tmp_path / "out" / name, workers=1, stream=None)
    assert cli.main(["report", str(tmp_path / "out"), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "*arm tight*: 2 different runs have" in err and "plant.rtol" in err
    assert not (tmp_path / "out" / "fig4_arm_positions.png").exists()


def test_paper_runs_are_chosen_by_their_parameters(archive_dir):
    studies = [report.load_index(d) for d in report.study_dirs(archive_dir)]
    for label, R in (("arm tight", 1e-12), ("arm printed", 1e-8)):
        chosen = report.choose(studies, label)
        p = chosen.study.parameters[chosen.run["id"]]  # under the systems' names
        assert chosen.study.name == "nominal"
        assert p["controller.R_11"] == p["controller.R_22"] == R
        assert p["controller.theta"] == 50
    chosen = report.choose(studies, "integral printed")
    p = chosen.study.parameters[chosen.run["id"]]
    assert (p["controller.integral"], p["controller.printed_alpha"], p["plant.delta_m2"],
            p["controller.Ts"]) == (1, 1, 5, 0.001)


def test_failed_runs_are_marked_in_the_sweep_plot_not_dropped(archive_dir):
    st = report.load_index(archive_dir / "mismatch")
    failed = [r for r in st.runs if r["status"] == "failed"]
    assert len(failed) == 1
    ts, integral = _N["Ts"], _N["integral"]
    runs = [{**r, "labels": {ts: 0.001, **r["labels"]}} for r in st.runs]
    fig = sweep_plots.line_figure(st.name, ts, runs, st.metrics, [integral], signal_map.UNITS)
    crosses = [ln for ax in fig.axes for ln in ax.get_lines()
               if ln.get_marker() == "x" and ln.get_color() == "red" and len(ln.get_xdata())]
    assert len(crosses) == 1 and crosses[0].get_xdata()[0] == 0.05
    assert "failed run" in [t.get_text() for t in fig.legends[0].get_texts()]


def _fields(schema: dict, prefix: tuple = ()) -> set[tuple]:
    out = set()
    for k, sub in schema.get("properties", {}).items():
        out.add(prefix + (k,))
        if sub.get("type") == "object":
            out |= _fields(sub, prefix + (k,))
    return out


def test_foxglove_layouts_are_valid_json_naming_existing_topics_and_fields(archive_dir):
    from mcap.reader import make_reader

    for kind, some_run in (("arm", "nominal"), ("unicycle", "unicycle")):
        layout = json.loads((archive_dir / f"foxglove_layout_{kind}.json").read_text())
        assert set(layout) >= {"configById", "layout"}
        ids = set(layout["configById"])
        assert ids and all(i.startswith("Plot!") for i in ids)

        def leaves(node):
            return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

        assert sorted(leaves(layout["layout"])) == sorted(ids)
        # every run file of the loop has every path the layout plots
        for mcap_file in (archive_dir / some_run / "runs").glob("*.mcap"):
            with open(mcap_file, "rb") as f:
                summary = make_reader(f).get_summary()
            topics = {ch.topic: _fields(json.loads(summary.schemas[ch.schema_id].data))
                      for ch in summary.channels.values()}
            paths = [p["value"] for cfg in layout["configById"].values() for p in cfg["paths"]]
            paths += [c["xAxisPath"]["value"] for c in layout["configById"].values()
                      if "xAxisPath" in c]
            assert len(paths) >= (12 if kind == "arm" else 6)
            for path in paths:
                topic = next(t for t in topics if path.startswith(t + "."))
                assert tuple(path[len(topic) + 1:].split(".")) in topics[topic], path


def test_signal_map_reads_fmu_names_and_the_core_backends_older_names_alike():
    t = np.linspace(0, 1, 5)
    new = {n: t * i for i, n in enumerate(n for names in signal_map.ARM.values() for n in names)}
    old_of = {v: k for k, v in signal_map.LEGACY.items()}
    old = {old_of.get(n, n): a for n, a in new.items()}
    a, b = signal_map.plot_signals(new), signal_map.plot_signals(old)
    assert set(a) == set(signal_map.ARM) and a.keys() == b.keys()
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert a["x_hat"].shape == (5, 4)
    uni = signal_map.plot_signals({"plant.x": t, "plant.y": t, "plant.theta": t,
                                   "reference.x_ref": 0 * t, "reference.y_ref": 0 * t,
                                   "reference.theta_ref": t})
    assert np.allclose(uni["e_r"], np.sqrt(2) * t)


def test_report_of_a_folder_without_an_index_exits_2(tmp_path, capsys):
    assert cli.main(["report", str(tmp_path)]) == 2
    assert "no manifest.json" in capsys.readouterr().err


def test_demo_runs_the_study_files_and_writes_the_report(tmp_path, capsys):
    studies = tmp_path / "studies"
    studies.mkdir()
    (studies / "uni.yaml").write_text(yaml.safe_dump(_studies()["unicycle"]), encoding="utf-8")
    (studies / "broken.yaml").write_text("study: broken\nsystem: 3\n", encoding="utf-8")
    out = tmp_path / "results"
    assert cli.main(["demo", "--out", str(out), "--studies", str(studies), "--workers", "1"]) == 0
    printed = capsys.readouterr().out
    assert "broken.yaml: invalid, skipped" in printed
    assert f"report written to {(out / 'report.md').resolve()}" in printed
    assert (out / "uni" / "summary.csv").is_file() and (out / "fig1_unicycle_path.png").is_file()


def test_demo_falls_back_to_the_core_presets_without_study_files(tmp_path, monkeypatch, capsys):
    from taylor_npc.cli import demo

    called = []
    monkeypatch.setattr(demo, "run_demo", lambda out, stream=None: called.append(out) or [])
    assert cli.main(["demo", "--out", str(tmp_path / "r"), "--studies", str(tmp_path)]) == 0
    assert called == [tmp_path / "r"]
    assert "core simulator" in capsys.readouterr().out

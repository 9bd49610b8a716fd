"""`taylor-npc report` on damaged archives (issue 13, point 6): it writes what it can,
lists every unreadable or missing item in report.md and on stderr, never counts a
missing run as ok, and exits 1."""

from __future__ import annotations

import json
import os
import shutil

import pytest

from study_helpers import write_study
from taylor_npc.cli import main
from taylor_npc.studies.runner import run_study
from taylor_npc.studies.schema import load_study

BODY = """\
design: {grid: {k: [1, 2, 3]}}
metrics:
  e_rms: {type: rms_error, signals: [plant.x], references: [reference.r]}
"""


@pytest.fixture(scope="module")
def archive(tmp_path_factory):
    d = tmp_path_factory.mktemp("archive")
    out = d / "good"
    run_study(load_study(write_study(d, BODY)), out, workers=1, stream=None)
    return out


def damaged(tmp_path, archive, how):
    root = tmp_path / "root"
    shutil.copytree(archive, root / "bad")
    shutil.copytree(archive, root / "good")
    bad = root / "bad"
    runs = sorted((bad / "runs").glob("*.mcap"))
    how(bad, runs)
    return root


CASES = {
    "truncated-manifest": lambda d, r: (d / "manifest.json").write_text(
        (d / "manifest.json").read_text()[:200]),
    "manifest-is-a-list": lambda d, r: (d / "manifest.json").write_text("[1, 2, 3]"),
    "manifest-runs-not-a-list": lambda d, r: (d / "manifest.json").write_text('{"runs": 5}'),
    "manifest-binary": lambda d, r: (d / "manifest.json").write_bytes(os.urandom(300)),
    "truncated-run-file": lambda d, r: r[0].write_bytes(r[0].read_bytes()[:500]),
    "random-bytes-run-file": lambda d, r: r[0].write_bytes(os.urandom(2000)),
    "run-files-deleted": lambda d, r: [p.unlink() for p in r],
    "run-file-is-a-folder": lambda d, r: (r[0].unlink(), r[0].mkdir()),
    # json.loads recurses once per level: this was a RecursionError (issue 24, point 5)
    "manifest-deeply-nested": lambda d, r: (d / "manifest.json").write_text(
        '{"runs": [], "metrics": ' + "[" * 100_000 + "]" * 100_000 + "}"),
    # issue 24: a FIFO blocks a reader until a writer comes; it is refused, never opened
    "run-file-is-a-fifo": lambda d, r: (r[0].unlink(), os.mkfifo(r[0])),
    "manifest-is-a-fifo": lambda d, r: ((d / "manifest.json").unlink(),
                                        os.mkfifo(d / "manifest.json")),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_report_survives(tmp_path, capsys, archive, case, no_hang):
    root = damaged(tmp_path, archive, CASES[case])
    rc = main(["report", str(root)])
    cap = capsys.readouterr()
    assert rc == 1, cap.err
    assert "Traceback" not in cap.err
    skipped = [ln for ln in cap.err.splitlines() if ln.startswith("taylor-npc report: skipped: ")]
    assert skipped and all(str(root / "bad") in ln for ln in skipped), cap.err
    md = (root / "report.md").read_text()
    assert "## Skipped" in md
    for ln in skipped:
        assert ln.removeprefix("taylor-npc report: skipped: ") in md
    # The intact study is reported in full; the damaged runs are never counted ok.
    man = json.loads((root / "good" / "manifest.json").read_text())
    n_bad_ok = {"truncated-run-file": 2, "random-bytes-run-file": 2, "run-file-is-a-folder": 2,
                "run-file-is-a-fifo": 2, "run-files-deleted": 0}.get(case, 0)
    assert f"{man['counts']['ok'] + n_bad_ok} runs ok" in md
    if "fifo" in case:
        assert any("a FIFO (named pipe)" in ln for ln in skipped), skipped


def test_an_intact_archive_reports_with_exit_0(tmp_path, capsys, archive):
    root = tmp_path / "root"
    shutil.copytree(archive, root / "good")
    assert main(["report", str(root)]) == 0
    assert "## Skipped" not in (root / "report.md").read_text()
    assert "taylor-npc report: skipped" not in capsys.readouterr().err

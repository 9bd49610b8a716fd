"""The study index written again as runs finish (studies/index.py RunIndex).

Each write must hold exactly what the entries say at that moment (the manifest read
back as JSON equals the manifest built from scratch; the summary equals the one
write_index makes afresh), only the entries changed since are encoded again, and a write
with nothing changed leaves both files alone.
"""

from __future__ import annotations

import csv
import io
import json
import math

import numpy as np
import pytest

from study_helpers import write_study
from taylor_npc.archive.runs import read_index
from taylor_npc.studies.index import MANIFEST, SUMMARY, RunIndex, entry, write_index
from taylor_npc.studies.plan import plan_runs
from taylor_npc.studies.schema import load_study

DESIGN = """\
design: {grid: {k: [1, 2, 4], r: [1, 2]}}
metrics:
  e_rms: {type: rms_error, signals: [plant.x], references: [reference.r]}
"""


@pytest.fixture
def toy(tmp_path):
    """A study of six runs, its plan, pending entries, and an index written once."""
    study = load_study(write_study(tmp_path, DESIGN))
    plan = plan_runs(study)
    entries = [entry(r) for r in plan]
    out = tmp_path / "out"
    out.mkdir()
    index = RunIndex(study, out, plan)
    index.write(entries)
    return study, plan, entries, out, index


def files(out):
    return {n: (out / n).read_bytes() for n in (MANIFEST, SUMMARY)}


def stamps(out):
    return {n: ((out / n).stat().st_ino, (out / n).stat().st_mtime_ns) for n in (MANIFEST, SUMMARY)}


def without_updated(manifest: dict) -> dict:
    return {k: v for k, v in manifest.items() if k != "updated"}


def test_each_write_holds_what_the_entries_say_and_only_changed_lines_change(toy, tmp_path):
    study, plan, entries, out, index = toy
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    man = json.loads((out / MANIFEST).read_text())
    assert man["counts"] == {"ok": 0, "failed": 0, "pending": 6}
    assert [r["id"] for r in man["runs"]] == [r.id for r in plan]
    lines_before = (out / MANIFEST).read_text().splitlines()

    index.update(entries[1], status="ok", metrics={"e_rms": 0.25}, timings={"run_s": 0.5})
    index.update(entries[4], status="failed", error="diverged", metrics={"e_rms": math.nan})
    index.write(entries)
    lines_after = (out / MANIFEST).read_text().splitlines()
    changed = [i for i, (a, b) in enumerate(zip(lines_before, lines_after)) if a != b]
    runs_start = lines_after.index(' "runs": [') + 1
    # the time stamp, the counts, and the two runs' lines
    assert [i for i in changed if i >= runs_start] == [runs_start + 1, runs_start + 4]
    back = read_index(out)
    assert back["counts"] == {"ok": 1, "failed": 1, "pending": 4}
    assert back["runs"][1]["metrics"] == {"e_rms": 0.25} and back["runs"][1]["status"] == "ok"
    assert math.isnan(back["runs"][4]["metrics"]["e_rms"])
    assert back["runs"][4]["error"] == "diverged"

    # the same as an index written from scratch for these entries
    write_index(study, fresh, entries, plan)
    assert without_updated(json.loads((out / MANIFEST).read_text())) == \
        without_updated(json.loads((fresh / MANIFEST).read_text()))
    assert (out / SUMMARY).read_bytes() == (fresh / SUMMARY).read_bytes()
    assert "nan" in (out / SUMMARY).read_text().splitlines()[5]


def test_a_write_with_nothing_changed_leaves_the_files_alone(toy):
    study, plan, entries, out, index = toy
    before, when = files(out), stamps(out)
    index.write(entries)
    assert files(out) == before and stamps(out) == when
    # a new index (a rerun) finds the same manifest on disk and leaves it too
    RunIndex(study, out, plan).write(entries)
    assert files(out) == before and stamps(out) == when
    index.update(entries[0], status="ok", metrics={"e_rms": 1.0})
    index.write(entries)
    assert files(out) != before


def test_summary_rows_follow_new_columns(toy):
    _study, _plan, entries, out, index = toy
    header = (out / SUMMARY).read_text().splitlines()[0].split(",")
    # a label that appears later (an optimiser's trial) adds a column to every row
    index.update(entries[2], labels={**entries[2]["labels"], "trial": 7})
    index.write(entries)
    rows = (out / SUMMARY).read_text().splitlines()
    new_header = rows[0].split(",")
    assert "trial" in new_header and "trial" not in header
    assert all(len(r.split(",")) == len(new_header) for r in rows[1:])
    assert rows[3].split(",")[new_header.index("trial")] == "7"


@pytest.mark.parametrize("change", [
    {}, {"metrics": {"e_rms": math.nan}}, {"metrics": {"e_rms": math.inf, "j": 2.5e-300}},
    {"metrics": {"e_rms": np.float64(0.125)}, "seed": np.int64(3)},
    {"error": "diverged: plant.q1 is null at t = 0.5 s"}, {"error": "θ ≠ 0, “quoted”\nline"},
    {"labels": {"trial": 7, "payload": None}}, {"timings": {"run_s": 1e-05, "total_s": 1e16}},
], ids=["plain", "nan", "inf", "numpy", "null-text", "unicode", "none", "exponents"])
def test_each_entry_line_reads_back_as_the_json_module_writes_it(toy, change):
    """The manifest's lines (orjson where it writes what the json module would, the
    json module where a value needs jsonable) read back as the same JSON."""
    from taylor_npc.common.records import jsonable
    from taylor_npc.studies.index import _entry_line

    _study, _plan, entries, _out, _index = toy
    r = {**entries[0], **change}
    line = _entry_line(r)
    assert "\n" not in line
    assert json.loads(line) == json.loads(json.dumps(jsonable(r), allow_nan=False))


def test_summary_rows_quote_what_csv_must_quote_and_read_back(toy):
    """A row made as its run finishes is the csv module's row: an error with commas,
    quotes and a line break, a label with a comma, a NaN metric read back by
    csv.reader as the values they are (repr for floats)."""
    _study, _plan, entries, out, index = toy
    error = 'metric: ValueError: "a, b"\nsecond line'
    index.update(entries[0], status="failed", error=error, metrics={"e_rms": math.nan},
                 labels={**entries[0]["labels"], "note": "x, y"}, timings={"run_s": 0.125})
    index.write(entries)
    rows = list(csv.reader(io.StringIO((out / SUMMARY).read_text(), newline="")))
    head, first = rows[0], dict(zip(rows[0], rows[1]))
    assert len(rows) == len(entries) + 1 and all(len(r) == len(head) for r in rows)
    assert first["error"] == error and first["note"] == "x, y" and first["status"] == "failed"
    assert first["e_rms"] == "nan" and first["wall_s"] == "0.125"
    assert first["run_id"] == entries[0]["id"] and first["file"] == entries[0]["file"]
    assert dict(zip(head, rows[2]))["note"] == ""  # a column other runs do not have

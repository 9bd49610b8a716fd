"""The study index: ``manifest.json`` and ``summary.csv``, rebuilt from the run files.

Output folder layout
--------------------
::

    DIR/study.yaml        copy of the study file
    DIR/manifest.json     the study index: every planned run, its status and metrics
    DIR/summary.csv       one row per run: id, status, design values, metrics
    DIR/runs/<id>.mcap    one archive per finished run (ok or failed)

The run files are the source of truth. A run is finished when ``runs/<id>.mcap``
exists under its final name (it is renamed there only when complete); the index files
are rewritten from them and can always be rebuilt.
"""

from __future__ import annotations

import collections
import csv
import hashlib
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import orjson

from ..archive import runs as archive
from ..common.records import jsonable
from .plan import PlannedRun
from .schema import Study

__all__ = ["RUNS_SUBDIR", "MANIFEST", "SUMMARY", "StudyOutcome", "atomic_write_text",
           "summary_columns", "RunIndex", "write_index", "entry", "scan_finished", "previous_timings",
           "kept_timings",
           "wall_s"]

RUNS_SUBDIR = "runs"
MANIFEST = "manifest.json"
SUMMARY = "summary.csv"


@dataclass
class StudyOutcome:
    """What a call of :func:`run_study` did.

    Attributes
    ----------
    runs : list of dict
        One entry per planned run, in design order: id, status, error, seed, labels,
        parameters (set by the study), metrics, timings, file.
    executed : int
        Runs executed by this call (the rest were already finished).
    wall_s : float
    """

    runs: list[dict[str, Any]]
    executed: int
    wall_s: float
    out_dir: Path = field(default_factory=Path)

    @property
    def n_failed(self) -> int:
        return sum(r["status"] == "failed" for r in self.runs)

    @property
    def n_ok(self) -> int:
        return sum(r["status"] == "ok" for r in self.runs)


def atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_name(archive.TMP_PREFIX + path.name)
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def summary_columns(study: Study, runs: list[dict[str, Any]]) -> tuple[list[str], list[str]]:
    keys: list[str] = []
    for r in runs:
        for k in list(r["labels"]) + list(r["parameters"]):
            if k not in keys:
                keys.append(k)
    return keys, list(study.metrics)


class RunIndex:
    """``manifest.json`` and ``summary.csv`` of one study, written again and again as its
    runs finish, each time from the text of the entries that did not change since.

    A runner rewrites the index while the runs go on, on a core its workers need: the
    manifest of a 1000-run study took 130 ms to write with the json module's indented
    encoder (pure Python), every run's entry encoded again each time. Here each entry
    is one line of the ``runs`` list, encoded by the C encoder (the same numbers and
    escapes), and again only after :meth:`update` changed it; the parts of the manifest
    that hold for the whole study (its hash, the system's identity, the FMU files) are
    made once.

    Parameters
    ----------
    study : Study
    out_dir : Path
    plan : list of PlannedRun
        Gives the FMU files the runs load (the manifest's ``fmus``).
    """

    def __init__(self, study: Study, out_dir: Path, plan: list[PlannedRun]) -> None:
        self.study, self.out_dir = study, out_dir
        files = {f.path: f.sha256 for r in plan for f in r.fmus.values()}
        self._head = {
            "study": study.name,
            "description": study.description,
            "study_file": str(study.path),
            "study_sha256": hashlib.sha256(study.text.encode()).hexdigest(),
            "system": study.system.identity(),
            "fmus": dict(sorted(files.items())),
            "metrics": study.metrics,
        }
        self._lines: dict[str, str] = {}  # run id -> its line of the manifest
        self._rows: dict[str, str] = {}  # run id -> its row of summary.csv
        self._columns: tuple | None = None  # the columns the rows were made for
        self._synced = False  # the manifest on disk is this index's (written or found so)
        self._summary_text: str | None = None  # summary.csv as on disk, once read
        self._buf = _Row()
        self._stale = True  # an entry changed since

    def update(self, entry: dict[str, Any], **fields: Any) -> None:
        """Change a run's entry (``status``, ``metrics``, ...): only through here, so that
        its line and row are made again: here, as the run finishes (the last write of a
        study then only joins them: it followed the last run, and encoded every entry
        again, 15 ms for 1000 short runs)."""
        entry.update(fields)
        self._stale = True
        self._lines[entry["id"]] = _entry_line(entry)
        if self._columns is not None:
            self._rows[entry["id"]] = self._row(entry, *self._columns)
        else:
            self._rows.pop(entry["id"], None)

    def write(self, runs: list[dict[str, Any]]) -> None:
        """Write both files for the entries ``runs`` (in design order).

        A manifest that would differ from the one on disk only in its time stamp
        ``updated`` is not rewritten, so ``updated`` is when the index last changed and
        a rerun with nothing to do leaves both files byte-identical. The first write
        compares the two as read back from their JSON (a rerun's entries hold the same
        values, their keys perhaps in another order); the next ones write when an
        entry changed.
        """
        if self._synced and not self._stale:
            return
        statuses = collections.Counter(r["status"] for r in runs)
        head = {**self._head,
                "updated": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                "counts": {s: statuses[s] for s in ("ok", "failed", "pending")}}
        text = json.dumps(jsonable(head), indent=1, allow_nan=False)
        lines = [self._line(r) for r in runs]
        text = (text[:-2] + ',\n "runs": '
                + ("[\n  " + ",\n  ".join(lines) + "\n ]" if lines else "[]") + "\n}\n")
        path = self.out_dir / MANIFEST
        if self._synced or _changed(path, text):
            atomic_write_text(path, text)
        self._synced, self._stale = True, False
        summary = self._summary(runs)
        # the file on disk is read once (a rerun finds it as it would write it), then
        # known: the text this index last wrote
        if self._summary_text is None:
            self._summary_text = _read(self.out_dir / SUMMARY)
        if self._summary_text != summary:
            atomic_write_text(self.out_dir / SUMMARY, summary)
            self._summary_text = summary

    def _line(self, r: dict[str, Any]) -> str:
        line = self._lines.get(r["id"])
        if line is None:
            line = _entry_line(r)
            self._lines[r["id"]] = line
        return line

    def _summary(self, runs: list[dict[str, Any]]) -> str:
        keys, metric_names = summary_columns(self.study, runs)
        if self._columns != (tuple(keys), tuple(metric_names)):
            self._columns, self._rows = (tuple(keys), tuple(metric_names)), {}
        rows = [self._buf.row(["run_id", "status"] + keys + ["seed"] + metric_names
                              + ["wall_s", "error", "file"])]
        for r in runs:
            row = self._rows.get(r["id"])
            if row is None:
                row = self._rows[r["id"]] = self._row(r, self._columns[0], self._columns[1])
            rows.append(row)
        return "".join(rows)

    def _row(self, r: dict[str, Any], keys: tuple, metric_names: tuple) -> str:
        """A run's row of summary.csv for these columns (made as each run finishes, on
        a core the workers need: one list, filled in place)."""
        labels, parameters, metrics = r["labels"], r["parameters"], r["metrics"]
        row = [r["id"], r["status"]]
        row += [_fmt_csv(labels[k] if k in labels else parameters.get(k, "")) for k in keys]
        row.append(r["seed"])
        row += [_fmt_csv(metrics.get(m, "")) for m in metric_names]
        row += [_fmt_csv(wall_s(r["timings"])), r["error"], r["file"]]
        return self._buf.row(row)


class _Row:
    """One csv row at a time: the csv module's writer, writing each row to a list it
    is taken from (a StringIO emptied and read for each row cost as much again)."""

    def __init__(self) -> None:
        self._written: list[str] = []
        self.write = self._written.append  # the writer's file: one call per row
        self.writer = csv.writer(self, lineterminator="\n")

    def row(self, values: list[Any]) -> str:
        """``values`` as one row of summary.csv (the csv module's quoting and escapes)."""
        self.writer.writerow(values)
        return self._written.pop()


def _entry_line(r: dict[str, Any]) -> str:
    """One entry of the manifest's ``runs``, as one line of JSON.

    orjson writes an entry that holds only what JSON holds as it is (nearly all) ten
    times faster than the json module (a 1000-run study's index was written in 18 ms,
    twice before its first run and after its last); it writes no spaces, and numbers
    as their shortest round-trip form, as json does. It writes ``null`` for a
    non-finite float and refuses numpy scalars, keys that are not text and integers
    beyond 64 bits: such an entry (a NaN metric of a failed run; ``null`` in any text of
    it) is written as :func:`~taylor_npc.common.records.jsonable` says instead.
    """
    try:
        line = orjson.dumps(r)
        if b"null" not in line:
            return line.decode()
    except TypeError:
        pass
    return json.dumps(jsonable(r), allow_nan=False)


def write_index(study: Study, out_dir: Path, runs: list[dict[str, Any]],
                plan: list[PlannedRun]) -> None:
    """Write ``manifest.json`` and ``summary.csv`` for the given run entries, once
    (:class:`RunIndex` for an index written again as the runs finish).

    ``plan`` gives the FMU files the runs load (the manifest's ``fmus``). A manifest
    that would differ from the one on disk only in its time stamp ``updated`` is not
    rewritten, so ``updated`` is when the index last changed and a rerun with nothing to
    do leaves both files byte-identical.
    """
    RunIndex(study, out_dir, plan).write(runs)


def wall_s(timings: Mapping[str, float]) -> Any:
    """The ``wall_s`` of a run in ``summary.csv``: its wall time to its result
    (``run_s``, which its file holds, so that the summary can be rebuilt from the run
    files alone); empty for a run without it (pending, or its worker died)."""
    return timings.get("run_s", "")


def _read(path: Path) -> str | None:
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return None


def _changed(path: Path, text: str) -> bool:
    """False when ``path`` holds the manifest of ``text`` but for its time stamp (both
    as read back from their JSON)."""
    old = _read(path)
    if old is None:
        return True
    try:
        before = json.loads(old)
    except ValueError:
        return True
    if not isinstance(before, dict):
        return True
    before.pop("updated", None)
    now = json.loads(text)
    now.pop("updated", None)
    return before != now


def previous_timings(out_dir: Path) -> dict[str, dict[str, float]]:
    """Run id -> timings of the manifest on disk (empty when there is none, or it is
    unreadable): the times measured after a run's file was written (``write_s``,
    ``total_s``) are nowhere else, and a rerun keeps them."""
    text = _read(out_dir / MANIFEST)
    try:
        runs = json.loads(text)["runs"] if text is not None else []
        return {str(r["id"]): dict(r["timings"]) for r in runs
                if isinstance(r, dict) and isinstance(r.get("timings"), dict)}
    except (ValueError, KeyError, TypeError):
        return {}


def kept_timings(in_file: dict[str, float], indexed: dict[str, float]) -> dict[str, float]:
    """A finished run's timings: those its file holds, and the ones measured after it
    was written (``write_s``, ``total_s``) from the previous index, when that index
    describes this same file (its other timings agree)."""
    same = bool(in_file) and all(indexed.get(k) == v for k, v in in_file.items())
    return {**in_file, **({k: indexed[k] for k in ("write_s", "total_s") if k in indexed}
                          if same else {})}


def _fmt_csv(v: Any) -> Any:
    return repr(v) if isinstance(v, float) else v


def entry(run: PlannedRun, status: str = "pending", error: str = "",
           metrics: Mapping[str, float] | None = None,
           timings: Mapping[str, float] | None = None) -> dict[str, Any]:
    """A run's entry in ``manifest.json``."""
    return {"id": run.id, "status": status, "error": error, "seed": run.seed,
            "labels": dict(run.labels), "parameters": dict(run.study_set),
            "fmu_sha256": run.fmu_sha256,
            "metrics": dict(metrics or {}), "timings": dict(timings or {}),
            "file": f"{RUNS_SUBDIR}/{run.id}.mcap"}


def scan_finished(runs_dir: Path) -> dict[str, dict[str, Any]]:
    """Finished runs in a folder: id -> decoded ``run`` record. Removes temporary files.

    A file that is not a complete MCAP file (which the atomic rename should make
    impossible) is not taken as finished: it is renamed ``*.unreadable`` and rerun.
    """
    out = {}
    for p in sorted(runs_dir.iterdir()):
        if archive.is_temporary(p):
            p.unlink()
            continue
        if p.suffix != ".mcap":
            continue
        try:
            rec = archive.decode_run_record(archive.read_run_metadata(p)["run"])
        except Exception:
            p.rename(p.with_suffix(".mcap.unreadable"))
            continue
        if rec.get("id") == p.stem:
            out[p.stem] = rec
    return out



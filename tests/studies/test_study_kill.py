"""kill -9 at any moment, then restart: the study finishes, finished runs are kept."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time

from study_helpers import cli, cli_env, write_study
from taylor_npc.archive.runs import read_run_metadata
from taylor_npc.studies.runner import plan_runs
from taylor_npc.studies.schema import load_study

BODY = """\
parameters: {sleep: 0.25}
design: {grid: {k: [1, 2, 3, 4, 5, 6], r: [1, 2]}}
metrics:
  e_rms: {type: rms_error, signals: [plant.x], references: [reference.r]}
"""


def finished(out):
    d = out / "runs"
    return {p.name: (p.stat().st_ino, p.stat().st_mtime_ns)
            for p in d.glob("*.mcap")} if d.exists() else {}


def start(p, out):
    return subprocess.Popen(cli("run", str(p), "--out", str(out), "--workers", "2"),
                            env=cli_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)


def kill9(proc):
    os.killpg(proc.pid, signal.SIGKILL)  # the runner and its worker processes
    proc.wait(timeout=30)


def test_kill_9_and_resume(tmp_path):
    p = write_study(tmp_path, BODY)
    out = tmp_path / "out"
    plan = plan_runs(load_study(p))
    assert len(plan) == 12

    kept: dict[str, tuple[int, int]] = {}
    for at_least in (2, 5):  # two kills at different points of the study
        proc = start(p, out)
        deadline = time.monotonic() + 60
        while len(finished(out)) < at_least and time.monotonic() < deadline:
            time.sleep(0.02)
        kill9(proc)
        now = finished(out)
        assert len(now) >= at_least
        # Whatever a killed run left, every file under a final name is complete.
        for name in now:
            assert read_run_metadata(out / "runs" / name)["run"]["status"] == "ok"
        # Finished files are never recomputed by a restart.
        assert {k: now[k] for k in kept} == kept
        kept = now

    # A truncated file under a final name (not something the writer produces: the
    # rename comes after the last byte) must not pass for a finished run either.
    todo = [r.id for r in plan if f"{r.id}.mcap" not in kept]
    assert todo
    some_file = out / "runs" / next(iter(kept))
    (out / "runs" / f"{todo[0]}.mcap").write_bytes(some_file.read_bytes()[:500])
    (out / "runs" / ".tmp-left-by-a-killed-writer.mcap.abc").write_bytes(b"\x89MCAP0")

    proc = start(p, out)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err.decode()
    final = finished(out)
    assert len(final) == 12
    assert {k: final[k] for k in kept} == kept
    assert not [q for q in (out / "runs").iterdir() if q.name.startswith(".tmp-")]
    assert (out / "runs" / f"{todo[0]}.mcap.unreadable").exists()
    man = json.loads((out / "manifest.json").read_text())
    assert man["counts"] == {"ok": 12, "failed": 0, "pending": 0}
    assert "12/12 runs done, 0 failed" in err.decode()


def test_ctrl_c_stops_cleanly_and_resumes(tmp_path):
    p = write_study(tmp_path, BODY)
    out = tmp_path / "out"
    proc = start(p, out)
    deadline = time.monotonic() + 60
    while len(finished(out)) < 2 and time.monotonic() < deadline:
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal sends to the whole group
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err.decode()
    assert "interrupted: finished runs are kept" in err.decode()
    kept = finished(out)
    man = json.loads((out / "manifest.json").read_text())
    # The index lists what the runner had seen finish; a worker may still have completed
    # the run it was writing (the files, not the index, say what is finished).
    # (Under load the runner may not yet have received the result of a file that is
    # already complete, so the index can list fewer than the folder holds.)
    listed = {r["file"].split("/")[1] for r in man["runs"] if r["status"] == "ok"}
    assert listed <= set(kept) and 2 <= len(kept) < 12
    proc = start(p, out)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err.decode()
    final = finished(out)
    assert len(final) == 12 and {k: final[k] for k in kept} == kept

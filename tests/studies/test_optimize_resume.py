"""An optimisation killed at any moment and run again gives the trials of an
uninterrupted one: no finished trial repeated, the same trial count and best value.

Optuna's journal is an append-only log, so a prefix of the journal of a finished
optimisation *is* the state a kill at that line left behind (with the run files that
existed then). ``test_resume_from_every_line_of_a_batch`` resumes from each such state
of one whole batch; ``test_kill_9_mid_optimisation_and_rerun`` does it for real.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import time

import pytest

from study_helpers import cli, cli_env, write_study
from taylor_npc.studies.runner import run_study
from taylor_npc.studies.schema import load_study

pytestmark = pytest.mark.xdist_group("optimize-resume")  # its module fixture

BODY = """\
design:
  optimize:
    parameters:
      k: {low: 0.5, high: 8, scale: log}
      gains: {choices: [low, high]}
    objectives: {e_rms: minimize}
    constraints: ["u_max <= 6"]
    sampler: {name: tpe, startup_trials: 2}
    trials: 8
    batch: 2
    baselines:
      start: {k: 1, gains: low}
metrics:
  e_rms: {type: rms_error, signals: [plant.x], references: [reference.r]}
  u_max: {type: max_control, signals: [controller.u]}
"""

RUNNING, COMPLETE, FAIL = 0, 1, 3


def record(out):
    return json.loads((out / "optimization.json").read_text())


def trials(out):
    return [(t["number"], t["state"], t["params"], t["values"], t["run_id"])
            for t in record(out)["trials"]]


def states_after(lines: list[str]) -> dict[int, int]:
    """Trial number -> state after these journal lines (one study: trial id = number)."""
    out: dict[int, int] = {}
    for line in lines:
        op = json.loads(line)
        if op["op_code"] == 4:  # CREATE_TRIAL: RUNNING, or WAITING for a baseline
            out[len(out)] = op.get("state", RUNNING)
        elif op["op_code"] == 6:  # SET_TRIAL_STATE_VALUES
            out[op["trial_id"]] = op["state"]
    return out


def files(out):
    d = out / "runs"
    return {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in d.glob("*.mcap")}


def whole_run(tmp, body):
    s = load_study(write_study(tmp, body))
    out = tmp / "out"
    run_study(s, out, workers=1, stream=None)
    return s, out


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    return whole_run(tmp_path_factory.mktemp("whole"), BODY)


def test_resume_from_every_line_of_a_batch(tmp_path):
    # Four trials: the baseline and one random trial, then a batch of two drawn by TPE
    # from them.
    s, whole = whole_run(tmp_path, BODY.replace("trials: 8", "trials: 4"))
    lines = (whole / "optuna.journal").read_text().splitlines(keepends=True)
    run_of = {t[0]: t[4] for t in trials(whole)}
    # The lines of the second batch (trials 2 and 3): from the creation of trial 2 to
    # the line that finishes trial 3; a kill can fall between any two of them.
    first = next(i for i in range(len(lines)) if len(states_after(lines[:i + 1])) == 3)
    last = next(i for i in range(len(lines)) if states_after(lines[:i + 1]).get(3) == COMPLETE)
    assert last - first > 8  # asks, parameters, the runs' results, constraints, tells
    for cut in range(first, last + 1):
        running = [n for n, st in states_after(lines[:cut]).items() if st == RUNNING]
        for with_batch_files in (False, True) if running else (False,):
            out = tmp_path / f"cut{cut}-{int(with_batch_files)}"
            (out / "runs").mkdir(parents=True)
            journal = "".join(lines[:cut])
            if cut % 3 == 0:  # the kill cut the next line short
                journal += lines[cut][: len(lines[cut]) // 2]
            (out / "optuna.journal").write_text(journal)
            state = states_after(lines[:cut])
            # A trial's run file is there when it was told, and, at some moments, when
            # its run had finished but the batch was not yet told.
            present = [n for n, st in state.items()
                       if st in (COMPLETE, FAIL) or (with_batch_files and st == RUNNING
                                                     and n in run_of and n >= 2)]
            for n in present:
                shutil.copy(whole / "runs" / f"{run_of[n]}.mcap", out / "runs")
            kept = files(out)
            outcome = run_study(s, out, workers=1, stream=None)
            assert trials(out) == trials(whole), f"resumed after journal line {cut}"
            assert record(out)["best"] == record(whole)["best"]
            assert {k: files(out)[k] for k in kept} == kept  # no finished run repeated
            assert outcome.executed == 4 - len(present)


def test_kill_9_mid_optimisation_and_rerun(uninterrupted, tmp_path):
    _, whole = uninterrupted
    p = write_study(tmp_path, "parameters: {sleep: 0.3}\n" + BODY)
    slow = load_study(p)
    out = tmp_path / "out"
    proc = subprocess.Popen(cli("run", str(p), "--out", str(out), "--workers", "2"),
                            env=cli_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    deadline = time.monotonic() + 600
    while len(files(out) if (out / "runs").exists() else {}) < 3 and time.monotonic() < deadline:
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)  # the runner and its workers, mid-batch
    proc.wait(timeout=60)
    kept = files(out)
    assert 3 <= len(kept) < 8
    proc = subprocess.run(cli("run", str(p), "--out", str(out), "--workers", "2"),
                          env=cli_env(), capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr
    assert {k: files(out)[k] for k in kept} == kept  # no finished trial repeated
    assert len(files(out)) == 8
    # The same trials, best and trial count as an uninterrupted run of the same study
    # (sleep is a fixed parameter: the run ids differ, the draws and values do not).
    ref = tmp_path / "ref"
    run_study(slow, ref, workers=2, stream=None)
    assert [t[:4] for t in trials(out)] == [t[:4] for t in trials(ref)]
    assert [t[:4] for t in trials(out)] == [t[:4] for t in trials(whole)]
    assert record(out)["best"] == record(ref)["best"] == record(whole)["best"]
    assert "best trial" in proc.stdout

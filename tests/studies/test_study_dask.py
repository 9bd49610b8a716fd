"""The same study on a real Dask LocalCluster gives the same runs as the local pool."""

from __future__ import annotations

import os

import dask
import numpy as np
import pytest

from study_helpers import write_study
from taylor_npc.archive.runs import read_run
from taylor_npc.studies.runner import run_study
from taylor_npc.studies.schema import load_study

distributed = pytest.importorskip("distributed")

BODY = """\
parameters: {noise: 0.01}
design:
  list:
    - {k: 1, seed: 1}
    - {k: 1, seed: 2, crash: 1}
    - {k: 1, seed: 3, fail: 1}
    - {k: 3, seed: 1}
    - {k: 3, seed: 2}
    - {k: 3, seed: 3, fail: 1}
metrics:
  e_rms: {type: rms_error, signals: [plant.x], references: [reference.r]}
  u_max: {type: max_control, signals: [controller.u]}
"""


@pytest.fixture(scope="module")
def cluster():
    # Dask's default: a task on a worker that died is retried on another worker up to
    # allowed-failures times (innocent tasks queued on that worker succeed there), and
    # a task that kills every worker it meets ends as KilledWorker. One retry keeps
    # the crash case short; a saturation of 1.0 sends each worker one task at a time, so
    # that a dying worker takes no innocent task with it.
    with dask.config.set({"distributed.scheduler.allowed-failures": 1,
                          "distributed.scheduler.worker-saturation": 1.0}):
        # the scheduler serves HTTP even without a dashboard, on 8787 unless told: a
        # free port, so that two clusters at once (xdist workers) do not warn
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                      dashboard_address=":0") as c:
            yield c


def test_dask_and_local_give_identical_results(tmp_path, cluster):
    s = load_study(write_study(tmp_path, BODY))
    local = run_study(s, tmp_path / "local", workers=2, stream=None)
    dsk = run_study(s, tmp_path / "dask", scheduler=cluster.scheduler_address, stream=None)
    assert [r["id"] for r in dsk.runs] == [r["id"] for r in local.runs]
    assert [r["status"] for r in dsk.runs] == ["ok", "failed", "failed", "ok", "ok", "failed"]
    assert [r["status"] for r in local.runs] == [r["status"] for r in dsk.runs]
    for a, b in zip(local.runs, dsk.runs):
        assert a["metrics"] == b["metrics"] or a["status"] == "failed"
        fa, fb = read_run(tmp_path / "local" / a["file"]), read_run(tmp_path / "dask" / b["file"])
        assert fa.run["parameters"] == fb.run["parameters"]
        assert set(fa.signals) == set(fb.signals)
        for k in fa.signals:
            np.testing.assert_array_equal(fa.signals[k], fb.signals[k])
    crashed = [r for r in dsk.runs if r["parameters"].get("crash")]
    # Each run executes in a child of the Dask worker (so that the time limit can kill
    # it): a crash takes the child, the Dask worker lives on; same reason as locally.
    assert crashed and all(r["error"] == "worker process died while running this case "
                           "(exit code 3)" for r in crashed)
    assert [r["error"] for r in crashed] == [r["error"] for r in local.runs
                                             if r["parameters"].get("crash")]
    failed = [r for r in dsk.runs if r["parameters"].get("fail")]
    assert all(r["error"] == "toy failure on purpose" for r in failed)
    # Resuming on the cluster recomputes nothing.
    again = run_study(s, tmp_path / "dask", scheduler=cluster.scheduler_address, stream=None)
    assert again.executed == 0


def test_cli_scheduler_option(tmp_path, cluster):
    import subprocess

    from study_helpers import cli, cli_env

    p = write_study(tmp_path, "design: {grid: {k: [1, 2, 3]}}\n")
    proc = subprocess.run(cli("run", str(p), "--out", str(tmp_path / "out"), "--scheduler",
                              cluster.scheduler_address), env=cli_env(), capture_output=True,
                          text=True, timeout=900)  # a guard against a hang only
    assert proc.returncode == 0, proc.stderr
    assert "3 runs: 3 ok, 0 failed; 3 executed now" in proc.stdout
    # Each run executes in a child process of a Dask worker (the per-run time limit).
    pids = {read_run(f).metadata["run"]["parent_pid"]
            for f in (tmp_path / "out" / "runs").iterdir()}
    with distributed.Client(cluster) as client:
        worker_pids = {str(pid) for pid in client.run(os.getpid).values()}
    assert pids <= worker_pids  # run by the cluster's workers, not by local processes


def test_a_hanging_run_on_dask_is_killed_by_the_limit(tmp_path, cluster):
    # The hanging run alone under a short limit: whether an ordinary run fits in 2 s
    # depends on the machine's load, so the run that must succeed runs afterwards, on
    # the same cluster, with the default limit: the killed run did not take its
    # worker's ability to run with it.
    s = load_study(write_study(tmp_path, """\
        executor: {run_timeout: 2}
        design: {list: [{k: 2, hang: 1}]}
        """))
    out = run_study(s, tmp_path / "dask", scheduler=cluster.scheduler_address, stream=None)
    (hung,) = out.runs
    assert hung["status"] == "failed"
    assert hung["error"].startswith("timed out after 2 s")
    s = load_study(write_study(tmp_path, "design: {list: [{k: 1}]}\n", name="ok.yaml"))
    out = run_study(s, tmp_path / "dask-ok", scheduler=cluster.scheduler_address, stream=None)
    assert [r["status"] for r in out.runs] == ["ok"], out.runs[0]["error"]


def test_an_unreachable_scheduler_fails_in_one_line_and_writes_nothing(tmp_path):
    import socket
    import subprocess

    from study_helpers import cli, cli_env

    with socket.socket() as sock:  # a port nothing listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    p = write_study(tmp_path, "design: {list: [{k: 1}]}\n")
    out = tmp_path / "out"
    proc = subprocess.run(cli("run", str(p), "--out", str(out), "--scheduler",
                              f"tcp://127.0.0.1:{port}"),
                          env=cli_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"taylor-npc run: cannot reach the Dask scheduler at "
                               f"tcp://127.0.0.1:{port}")
    assert not out.exists()

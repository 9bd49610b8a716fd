"""Faults with real signals, a real full disk and a read-only folder (issue 13).

Every test drives ``taylor-npc run`` as a subprocess on the toy system and holds runs in
flight with the toy's gate file (``TOY_GATE``), never with wall time. After each fault:
no process of the runner survives (polled, up to 5 s), the index lists no run as failed
because of the fault, and a plain rerun completes with metrics identical to those of an
uninterrupted run.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from study_helpers import cli, cli_env, write_study

BODY = """\
design: {grid: {k: [1, 2, 3], r: [1, 2]}}
metrics:
  e_rms: {type: rms_error, signals: [plant.x], references: [reference.r]}
  e_max: {type: max_error, signals: [plant.x], references: [reference.r]}
"""


def children(pid: int) -> set[int]:
    """Every descendant of ``pid`` (from /proc)."""
    out, todo = set(), [pid]
    while todo:
        p = todo.pop()
        try:
            kids = Path(f"/proc/{p}/task/{p}/children").read_text().split()
        except OSError:
            continue
        for k in map(int, kids):
            if k not in out:
                out.add(k)
                todo.append(k)
    return out


def alive(pids: set[int]) -> set[int]:
    out = set()
    for p in pids:
        try:
            state = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            out.add(p)
    return out


def poll(cond, timeout: float = 30.0, what: str = "") -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


def start(study: Path, out: Path, gate: Path | None, *extra: str,
          new_session: bool = True) -> subprocess.Popen:
    env = cli_env()
    if gate is not None:
        env["TOY_GATE"] = str(gate)
    return subprocess.Popen(cli("run", str(study), "--out", str(out), "--workers", "2",
                                "--quiet", *extra),
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=new_session)


def started(gate: Path) -> list[Path]:
    return list(gate.parent.glob(gate.name + ".started.*"))


def metrics(out: Path) -> dict[str, dict]:
    man = json.loads((out / "manifest.json").read_text())
    return {r["id"]: (r["status"], r["metrics"]) for r in man["runs"]}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The study run without interruption: its metrics per run id."""
    d = tmp_path_factory.mktemp("reference")
    p = write_study(d, BODY)
    proc = subprocess.run(cli("run", str(p), "--out", str(d / "out"), "--quiet"),
                          env=cli_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    m = metrics(d / "out")
    assert len(m) == 6 and all(s == "ok" for s, _ in m.values())
    return m


def interrupted_then_rerun(tmp_path: Path, reference, send) -> tuple[str, dict]:
    p = write_study(tmp_path, BODY)
    out, gate = tmp_path / "out", tmp_path / "gate"
    proc = start(p, out, gate)
    poll(lambda: len(started(gate)) >= 2, what="two runs in flight")
    workers = children(proc.pid)
    assert len(workers) >= 2
    send(proc)
    try:
        _, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    # No process of the runner survives: polled, never a fixed sleep.
    poll(lambda: not alive(workers), timeout=5.0, what=f"workers {alive(workers)} to exit")
    err = err.decode()
    assert "Traceback" not in err and "Exception ignored" not in err, err
    if (out / "manifest.json").exists():
        man = json.loads((out / "manifest.json").read_text())
        assert man["counts"]["failed"] == 0, man["runs"]  # in flight: pending, not failed
    # The plain command, without the gate, completes the study.
    again = subprocess.run(cli("run", str(p), "--out", str(out), "--quiet"), env=cli_env(),
                           capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    assert metrics(out) == reference
    return err, proc.returncode


def test_kill_9_of_the_main_pid_only_leaves_no_orphan_and_no_stale_lock(tmp_path, reference):
    err, rc = interrupted_then_rerun(tmp_path, reference, lambda p: os.kill(p.pid, signal.SIGKILL))
    assert rc == -signal.SIGKILL


def test_sigterm_to_the_main_pid_is_an_interruption(tmp_path, reference):
    err, rc = interrupted_then_rerun(tmp_path, reference, lambda p: os.kill(p.pid, signal.SIGTERM))
    assert rc == 130
    assert "interrupted (SIGTERM): finished runs are kept; runs in flight stay pending" in err


def test_sigint_to_the_process_group_keeps_runs_in_flight_pending(tmp_path, reference):
    def ctrl_c(p):
        os.killpg(p.pid, signal.SIGINT)  # what a terminal sends on Ctrl-C

    err, rc = interrupted_then_rerun(tmp_path, reference, ctrl_c)
    assert rc == 130
    assert "KeyboardInterrupt" not in err


def test_sighup_is_an_interruption(tmp_path, reference):
    err, rc = interrupted_then_rerun(tmp_path, reference, lambda p: os.kill(p.pid, signal.SIGHUP))
    assert rc == 130 and "SIGHUP" in err


def test_a_lock_held_by_a_live_runner_is_refused_and_names_its_pid(tmp_path):
    p = write_study(tmp_path, BODY)
    out, gate = tmp_path / "out", tmp_path / "gate"
    first = start(p, out, gate)
    try:
        poll(lambda: len(started(gate)) >= 1, what="the first runner")
        second = subprocess.run(cli("run", str(p), "--out", str(out)), env=cli_env(),
                                capture_output=True, text=True, timeout=60)
        assert second.returncode == 2
        assert second.stderr.strip() == (f"taylor-npc run: {out} is in use by another "
                                         f"taylor-npc run (pid {first.pid} on {os.uname().nodename})")
    finally:
        gate.write_text("")
        first.communicate(timeout=60)
    assert first.returncode == 0


HOLDER = """\
import fcntl, json, os, sys
fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT)
fcntl.flock(fd, fcntl.LOCK_EX)
os.pwrite(fd, (json.dumps(json.loads(sys.argv[2])) + "\\n").encode(), 0)
print("held", flush=True)
sys.stdin.read()
"""


def test_a_lock_left_by_a_dead_runner_is_taken_over(tmp_path, reference):
    """An orphan still holds the lock of a runner that is gone (pid dead, or reused)."""
    p = write_study(tmp_path, BODY)
    out = tmp_path / "out"
    out.mkdir()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    record = json.dumps({"host": os.uname().nodename, "pid": dead.pid, "start": "1"})
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(out / ".lock"), record],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        proc = subprocess.run(cli("run", str(p), "--out", str(out), "--quiet"), env=cli_env(),
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stderr
        assert metrics(out) == reference
        rec = json.loads((out / ".lock").read_text())
        assert rec["pid"] != dead.pid and rec["host"] == os.uname().nodename
    finally:
        holder.stdin.close()
        holder.wait(timeout=10)


def test_a_run_that_hangs_is_killed_by_the_limit_and_the_study_goes_on(tmp_path):
    p = write_study(tmp_path, """\
        executor: {run_timeout: 1}
        design: {list: [{k: 1}, {k: 2, hang: 1}, {k: 3}]}
        metrics:
          e_rms: {type: rms_error, signals: [plant.x], references: [reference.r]}
        """)
    out = tmp_path / "out"
    proc = subprocess.Popen(cli("run", str(p), "--out", str(out), "--workers", "2", "--quiet"),
                            env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    assert "Traceback" not in err
    man = json.loads((out / "manifest.json").read_text())
    by_k = {r["parameters"]["k"]: r for r in man["runs"]}
    assert by_k[2.0]["status"] == "failed"
    assert by_k[2.0]["error"].startswith("timed out after 1 s")
    assert by_k[1.0]["status"] == by_k[3.0]["status"] == "ok"
    # The failure is archived like any other: the plain rerun does not run it again.
    assert (out / "runs" / f"{by_k[2.0]['id']}.mcap").is_file()


def test_run_timeout_option_overrides_the_study(tmp_path):
    p = write_study(tmp_path, """\
        executor: {run_timeout: 1000}
        design: {list: [{k: 2, hang: 1}]}
        """)
    out = tmp_path / "out"
    proc = subprocess.run(cli("run", str(p), "--out", str(out), "--quiet", "--run-timeout", "0.5"),
                          env=cli_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1, proc.stderr
    man = json.loads((out / "manifest.json").read_text())
    assert man["runs"][0]["error"].startswith("timed out after 0.5 s")


# --- storage faults -------------------------------------------------------------------------

NOISY = """\
study: noisy
system: {backend: python, callable: "toy_system:make", options: {t_final: 20.0}}
parameters: {Ts: 0.001, noise: 0.1}
design: {grid: {k: [1, 2, 3, 4, 5, 6, 7, 8]}}
metrics:
  e_rms: {type: rms_error, signals: [plant.x], references: [reference.r]}
"""

needs_root = pytest.mark.skipif(
    os.geteuid() != 0 or shutil.which("unshare") is None,
    reason="mounting a tmpfs needs root and unshare (a private mount namespace)")


def in_namespace(tmp_path: Path, script: str) -> subprocess.CompletedProcess:
    """Run a shell script as root in a private mount namespace (mounts vanish with it)."""
    sh = tmp_path / "script.sh"
    sh.write_text("set -u\n" + textwrap.dedent(script))
    env = cli_env()
    env["PY"] = sys.executable
    return subprocess.run(["unshare", "-m", "--propagation", "private", "sh", str(sh)],
                          env=env, capture_output=True, text=True, timeout=300)


@needs_root
def test_a_full_disk_stops_the_study_and_the_rerun_completes_it(tmp_path):
    study = tmp_path / "noisy.yaml"
    study.write_text(NOISY)
    ref = tmp_path / "ref"
    r = subprocess.run(cli("run", str(study), "--out", str(ref), "--quiet"), env=cli_env(),
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    sizes = sorted(p.stat().st_size for p in (ref / "runs").glob("*.mcap"))
    assert sizes[0] > 100_000  # noise does not compress: each file is big
    disk = tmp_path / "disk"
    disk.mkdir()
    room = int(3.5 * sizes[-1]) // 1024  # kB: about three runs fit
    res = in_namespace(tmp_path, f"""\
        mount -t tmpfs -o size={room}k tmpfs {disk}
        "$PY" -m taylor_npc.cli.run run {study} --out {disk}/out --quiet --workers 2 \
            2> {tmp_path}/err1; echo $? > {tmp_path}/rc1
        ls {disk}/out/runs > {tmp_path}/files1
        mount -o remount,size=64m {disk}
        "$PY" -m taylor_npc.cli.run run {study} --out {disk}/out --quiet \
            2> {tmp_path}/err2; echo $? > {tmp_path}/rc2
        cp {disk}/out/manifest.json {tmp_path}/manifest2.json
        """)
    assert res.returncode == 0, res.stderr
    err1 = (tmp_path / "err1").read_text()
    assert (tmp_path / "rc1").read_text().strip() == "1", err1
    lines = err1.strip().splitlines()
    assert len(lines) == 1, err1
    assert lines[0].startswith(f"taylor-npc run: cannot write {disk}/out")
    assert "No space left on device" in lines[0]
    written = [f for f in (tmp_path / "files1").read_text().split() if f.endswith(".mcap")]
    assert 1 <= len(written) < 8
    assert (tmp_path / "rc2").read_text().strip() == "0", (tmp_path / "err2").read_text()
    man = json.loads((tmp_path / "manifest2.json").read_text())
    assert man["counts"] == {"ok": 8, "failed": 0, "pending": 0}
    assert {r["id"]: r["metrics"] for r in man["runs"]} == {
        i: m for i, (_, m) in metrics(ref).items()}


@needs_root
def test_a_read_only_folder_is_refused_before_the_first_run(tmp_path):
    p = write_study(tmp_path, BODY)
    ro = tmp_path / "ro"
    ro.mkdir()
    res = in_namespace(tmp_path, f"""\
        mount -t tmpfs -o size=1m tmpfs {ro}
        mkdir {ro}/out
        mount -o remount,ro {ro}
        "$PY" -m taylor_npc.cli.run run {p} --out {ro}/out --quiet 2> {tmp_path}/err; \
            echo $? > {tmp_path}/rc
        ls -A {ro}/out > {tmp_path}/files
        """)
    assert res.returncode == 0, res.stderr
    err = (tmp_path / "err").read_text()
    assert (tmp_path / "rc").read_text().strip() == "2", err
    assert err.strip().splitlines() == [f"taylor-npc run: {ro}/out/runs: Read-only file system"]
    assert (tmp_path / "files").read_text() == ""

"""Faults with real signals, a real full disk and a read-only folder (issue 13).

Every test drives ``taylor-npc run`` as a subprocess on the toy system and holds runs in
flight with the toy's gate file (``TOY_GATE``), never with wall time. After each fault:
no process of the runner survives (polled, up to 60 s), the index lists no run as failed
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

from study_helpers import REPO, cli, cli_env, write_study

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


#: Seconds a subprocess or a poll may take before the test calls it hung: a guard against
#: a hang, never a measure of speed (the machine may be loaded twenty times over).
GUARD_S = 900.0


def poll(cond, timeout: float = GUARD_S, what: str = "") -> None:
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
                          env=cli_env(), capture_output=True, text=True, timeout=GUARD_S)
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
        _, err = proc.communicate(timeout=GUARD_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    # No process of the runner survives: polled, never a fixed sleep.
    poll(lambda: not alive(workers), timeout=60.0, what=f"workers {alive(workers)} to exit")
    err = err.decode()
    assert "Traceback" not in err and "Exception ignored" not in err, err
    if (out / "manifest.json").exists():
        man = json.loads((out / "manifest.json").read_text())
        assert man["counts"]["failed"] == 0, man["runs"]  # in flight: pending, not failed
    # The plain command, without the gate, completes the study.
    again = subprocess.run(cli("run", str(p), "--out", str(out), "--quiet"), env=cli_env(),
                           capture_output=True, text=True, timeout=GUARD_S)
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
                                capture_output=True, text=True, timeout=GUARD_S)
        assert second.returncode == 2
        assert second.stderr.strip() == (f"taylor-npc run: {out} is in use by another "
                                         f"taylor-npc run (pid {first.pid} on {os.uname().nodename})")
    finally:
        gate.write_text("")
        first.communicate(timeout=GUARD_S)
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
                              capture_output=True, text=True, timeout=GUARD_S)
        assert proc.returncode == 0, proc.stderr
        assert metrics(out) == reference
        rec = json.loads((out / ".lock").read_text())
        assert rec["pid"] != dead.pid and rec["host"] == os.uname().nodename
    finally:
        holder.stdin.close()
        holder.wait(timeout=GUARD_S)


def test_a_run_that_hangs_is_killed_by_the_limit_and_the_study_goes_on(tmp_path):
    """The hanging run alone under a short limit (an ok run inside a 1 s limit could fail
    under load); the study then goes on with the default limit and does not run the
    archived failure again."""
    hang = write_study(tmp_path, """\
        executor: {run_timeout: 1}
        design: {list: [{k: 2, hang: 1}]}
        metrics:
          e_rms: {type: rms_error, signals: [plant.x], references: [reference.r]}
        """, name="hang.yaml")
    out = tmp_path / "out"
    proc = subprocess.run(cli("run", str(hang), "--out", str(out), "--quiet"), env=cli_env(),
                          capture_output=True, text=True, timeout=GUARD_S)
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    (failed,) = json.loads((out / "manifest.json").read_text())["runs"]
    assert failed["status"] == "failed" and failed["error"].startswith("timed out after 1 s")
    # The failure is archived like any other: the whole study, with the default limit,
    # runs the others and not the hanging one again (it would hang until the guard).
    p = write_study(tmp_path, """\
        design: {list: [{k: 1}, {k: 2, hang: 1}, {k: 3}]}
        metrics:
          e_rms: {type: rms_error, signals: [plant.x], references: [reference.r]}
        """)
    proc = subprocess.Popen(cli("run", str(p), "--out", str(out), "--workers", "2", "--quiet"),
                            env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    _, err = proc.communicate(timeout=GUARD_S)
    assert proc.returncode == 1, err  # the archived failure is still a failed run
    man = json.loads((out / "manifest.json").read_text())
    by_k = {r["parameters"]["k"]: r for r in man["runs"]}
    assert by_k[2.0]["status"] == "failed" and by_k[2.0]["id"] == failed["id"]
    assert by_k[1.0]["status"] == by_k[3.0]["status"] == "ok"
    assert (out / "runs" / f"{by_k[2.0]['id']}.mcap").is_file()


def test_run_timeout_option_overrides_the_study(tmp_path):
    p = write_study(tmp_path, """\
        executor: {run_timeout: 1000}
        design: {list: [{k: 2, hang: 1}]}
        """)
    out = tmp_path / "out"
    proc = subprocess.run(cli("run", str(p), "--out", str(out), "--quiet", "--run-timeout", "0.5"),
                          env=cli_env(), capture_output=True, text=True, timeout=GUARD_S)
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
                          env=env, capture_output=True, text=True, timeout=GUARD_S)


@needs_root
def test_a_full_disk_stops_the_study_and_the_rerun_completes_it(tmp_path):
    study = tmp_path / "noisy.yaml"
    study.write_text(NOISY)
    ref = tmp_path / "ref"
    r = subprocess.run(cli("run", str(study), "--out", str(ref), "--quiet"), env=cli_env(),
                       capture_output=True, text=True, timeout=GUARD_S)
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


# --- signals in every phase of a run (issue 25) ----------------------------------------------

def held_at(phase: str, study: Path, out: Path, gate: Path, *extra: str) -> subprocess.Popen:
    """``taylor-npc run`` held at ``phase`` (``TAYLOR_NPC_PHASE_GATE``) until ``gate`` exists."""
    env = cli_env()
    env["TAYLOR_NPC_PHASE_GATE"] = f"{phase}:{gate}"
    proc = subprocess.Popen([sys.executable, "-m", "taylor_npc.cli", "run", str(study), "--out",
                             str(out), "--workers", "2", "--quiet", *extra],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    poll(lambda: Path(f"{gate}.reached").exists() or proc.poll() is not None, GUARD_S,
         what=f"the runner to reach {phase}")
    assert proc.poll() is None, proc.stderr.read().decode()
    return proc


PHASES = ["import", "validation", "planning", "pool", "index"]
SIGNALS = [(p, signal.SIGTERM) for p in PHASES] + [("import", signal.SIGINT),
                                                  ("planning", signal.SIGHUP)]


@pytest.mark.parametrize("phase,sig", SIGNALS, ids=[f"{p}-{s.name}" for p, s in SIGNALS])
def test_a_signal_in_any_phase_is_an_interruption(tmp_path, reference, phase, sig):
    """130 and the one message, however early or late the signal comes; nothing is
    written before the output folder is prepared; once it is, nothing is recorded
    failed and the plain rerun completes the study as if nothing had happened."""
    p = write_study(tmp_path, BODY)
    out, gate = tmp_path / "out", tmp_path / "gate"
    proc = held_at(phase, p, out, gate)
    os.kill(proc.pid, sig)
    _, err = proc.communicate(timeout=GUARD_S)
    why = "" if sig == signal.SIGINT else f" ({sig.name})"
    assert proc.returncode == 130, err
    assert err.decode().strip().splitlines() == [
        f"taylor-npc run: interrupted{why}: finished runs are kept; runs in flight stay "
        "pending; run the same command to resume"]
    if phase in ("import", "validation", "planning"):
        assert not out.exists()  # interrupted before anything was written: nothing to redo
        return
    man = out / "manifest.json"
    if man.exists():
        assert json.loads(man.read_text())["counts"]["failed"] == 0
    if phase == "index":  # every run file is written; only the index is behind
        assert len(list((out / "runs").glob("*.mcap"))) == 6
    again = subprocess.run(cli("run", str(p), "--out", str(out), "--quiet"), env=cli_env(),
                           capture_output=True, text=True, timeout=GUARD_S)
    assert again.returncode == 0, again.stderr
    assert metrics(out) == reference


# --- runs of another study in --out (issue 24, point 6) -----------------------------------------

def test_runs_of_another_study_are_refused_unless_allowed(tmp_path, reference):
    first = write_study(tmp_path, BODY, name="first.yaml")
    out = tmp_path / "out"
    assert subprocess.run(cli("run", str(first), "--out", str(out), "--quiet"), env=cli_env(),
                          capture_output=True, timeout=GUARD_S).returncode == 0
    before = {f.name: f.stat().st_mtime_ns for f in out.rglob("*") if f.is_file()}
    second = write_study(tmp_path, BODY.replace("r: [1, 2]", "r: [3]"), name="second.yaml",
                         header=TOY_HEADER_OTHER)
    refused = subprocess.run(cli("run", str(second), "--out", str(out)), env=cli_env(),
                             capture_output=True, text=True, timeout=GUARD_S)
    assert refused.returncode == 2
    assert refused.stderr.strip().splitlines() == [
        f"taylor-npc run: {out} holds 6 runs of another study ('toy'); use another --out, or "
        "--allow-other-studies to add this study's runs beside them"]
    assert {f.name: f.stat().st_mtime_ns for f in out.rglob("*") if f.is_file()
            and f.name != ".lock"} == {k: v for k, v in before.items() if k != ".lock"}
    allowed = subprocess.run(cli("run", str(second), "--out", str(out), "--allow-other-studies"),
                             env=cli_env(), capture_output=True, text=True, timeout=GUARD_S)
    assert allowed.returncode == 0, allowed.stderr
    assert "also holds 6 runs that are not part of this study (6 of another study)" in allowed.stderr
    assert json.loads((out / "manifest.json").read_text())["study"] == "other"
    assert len(list((out / "runs").glob("*.mcap"))) == 9


TOY_HEADER_OTHER = """\
study: other
system: {backend: python, callable: "toy_system:make", options: {t_final: 1.0}}
"""


# --- the FMU extraction cache (issue 24, point 4) -----------------------------------------------

@pytest.fixture(scope="module")
def arm_system(tmp_path_factory, fmus):
    """The shipped arm system file, its FMUs those built for this session; 10 ms runs."""
    d = tmp_path_factory.mktemp("arm-system")
    text = (REPO / "studies" / "systems" / "arm.yaml").read_text()
    text = text.replace("fmu_dir: ../../build/fmus", f"fmu_dir: {next(iter(fmus.values())).parent}")
    text = text.replace("stop: 3.0", "stop: 0.01")
    (d / "arm.yaml").write_text(text)
    return d / "arm.yaml"


def simulate(system: Path, out: Path, tmpdir: Path, **env_extra: str) -> subprocess.Popen:
    env = cli_env()
    env.update(TMPDIR=str(tmpdir), **env_extra)
    env.pop("TAYLOR_NPC_FMU_DIR", None)
    return subprocess.Popen([sys.executable, "-m", "taylor_npc.cli", "simulate", str(system),
                             "--out", str(out), "--quiet"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def cache_of(tmpdir: Path) -> Path:
    return tmpdir / f"taylor-npc-fmus-{os.getuid()}"


def test_a_damaged_cache_is_repaired_and_partial_folders_are_removed(tmp_path, arm_system):
    from taylor_npc.fmi.extraction import verify

    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir()
    try:
        first = simulate(arm_system, tmp_path / "a.mcap", tmpdir)
        assert first.wait(timeout=GUARD_S) == 0, first.stderr.read()
        folders = sorted(p for p in cache_of(tmpdir).iterdir())
        assert len(folders) == 3 and all(verify(f) for f in folders)
        so = next(cache_of(tmpdir).glob("*/binaries/linux64/ArmController.so"))
        so.unlink()  # a damaged cache: what a cleaner of /tmp or a full disk leaves
        assert not verify(so.parents[2])
        # A partial folder of a dead process (its pid recorded with another start time).
        dead = subprocess.Popen([sys.executable, "-c", "pass"])
        dead.wait()
        partial = cache_of(tmpdir) / f".tmp-{dead.pid}-1-abcdef"
        (partial / "binaries").mkdir(parents=True)
        (partial / "binaries" / "half.so").write_bytes(b"\0" * 1000)
        # ... and one of a live process (this one), which must be left alone.
        from taylor_npc.common.processes import start_time

        live = cache_of(tmpdir) / f".tmp-{os.getpid()}-{start_time(os.getpid())}-abcdef"
        live.mkdir()
        second = simulate(arm_system, tmp_path / "b.mcap", tmpdir)
        assert second.wait(timeout=GUARD_S) == 0, second.stderr.read()
        assert second.stderr.read() == ""
        assert so.is_file() and verify(so.parents[2])  # unpacked again, complete
        assert sorted(cache_of(tmpdir).iterdir()) == sorted([*folders, live])  # partial gone
        assert live.is_dir()
        from taylor_npc.archive.runs import read_run

        a, b = read_run(tmp_path / "a.mcap"), read_run(tmp_path / "b.mcap")
        assert b.run["status"] == "ok"
        assert all((a.signals[k] == b.signals[k]).all() for k in a.signals)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)  # about 180 MB


def test_kill_9_during_extraction_leaves_nothing_the_next_process_keeps(tmp_path, arm_system):
    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir()
    gate = tmp_path / "gate"
    try:
        proc = simulate(arm_system, tmp_path / "a.mcap", tmpdir,
                        TAYLOR_NPC_PHASE_GATE=f"extraction:{gate}")
        poll(lambda: Path(f"{gate}.reached").exists() or proc.poll() is not None, GUARD_S,
             what="an extraction in progress")
        partials = list(cache_of(tmpdir).glob(".tmp-*"))
        assert len(partials) == 1 and any(partials[0].rglob("*.so"))
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=GUARD_S)
        assert partials[0].is_dir()  # what kill -9 leaves
        again = simulate(arm_system, tmp_path / "b.mcap", tmpdir)
        assert again.wait(timeout=GUARD_S) == 0, again.stderr.read()
        assert not partials[0].exists() and not list(cache_of(tmpdir).glob(".*"))
        assert len(list(cache_of(tmpdir).iterdir())) == 3
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)


@needs_root
def test_a_full_tmpdir_while_fmus_unpack_stops_the_study_as_a_storage_fault(tmp_path, arm_system):
    """A real full tmpfs as $TMPDIR: exit 1 and one line naming the cache folder and the
    OS error; no run recorded failed; no partial folder left; the rerun with room
    completes every run."""
    study = tmp_path / "arm.yaml"
    study.write_text(textwrap.dedent(f"""\
        study: arm-cache
        system: {arm_system}
        design: {{grid: {{controller.theta: [40.0, 60.0]}}}}
        metrics:
          e_rms: {{type: rms_error, signals: [plant.q1], references: [reference.q_ref1]}}
        """))
    disk, out = tmp_path / "disk", tmp_path / "out"
    disk.mkdir()
    res = in_namespace(tmp_path, f"""\
        mount -t tmpfs -o size=24m tmpfs {disk}
        TMPDIR={disk} "$PY" -m taylor_npc.cli run {study} --out {out} --quiet --workers 2 \
            2> {tmp_path}/err1; echo $? > {tmp_path}/rc1
        ls -A {disk}/taylor-npc-fmus-{os.getuid()} > {tmp_path}/cache1
        cp {out}/manifest.json {tmp_path}/manifest1.json
        mount -o remount,size=512m {disk}
        TMPDIR={disk} "$PY" -m taylor_npc.cli run {study} --out {out} --quiet \
            2> {tmp_path}/err2; echo $? > {tmp_path}/rc2
        ls -A {disk}/taylor-npc-fmus-{os.getuid()} > {tmp_path}/cache2
        """)
    assert res.returncode == 0, res.stderr
    err1 = (tmp_path / "err1").read_text()
    assert (tmp_path / "rc1").read_text().strip() == "1", err1
    lines = err1.strip().splitlines()
    assert len(lines) == 1, err1
    assert lines[0].startswith(f"taylor-npc run: cannot write {disk}/taylor-npc-fmus-"
                               f"{os.getuid()}: No space left on device (unpacking ")
    assert lines[0].endswith("into the FMU extraction cache); the runs not written stay "
                             "pending, run the same command again once this is fixed")
    # Nothing half-unpacked is taken for complete; a worker stopped mid-extraction (the
    # runner kills the others on a storage fault) may leave its partial folder, which
    # the next run removes.
    assert not [n for n in (tmp_path / "cache1").read_text().split() if not n.startswith(".")]
    counts = json.loads((tmp_path / "manifest1.json").read_text())["counts"]
    assert counts == {"ok": 0, "failed": 0, "pending": 2}
    assert (tmp_path / "rc2").read_text().strip() == "0", (tmp_path / "err2").read_text()
    assert json.loads((out / "manifest.json").read_text())["counts"] == {
        "ok": 2, "failed": 0, "pending": 0}
    cache2 = (tmp_path / "cache2").read_text().split()
    assert len(cache2) == 3 and not [n for n in cache2 if n.startswith(".")]


# --- simulate interrupted while an FMU steps --------------------------------------------------

@pytest.fixture(scope="module")
def gated_system(tmp_path_factory, build_module):
    """A system of one test FMU whose first step waits on ``$TOY_GATE``."""
    d = tmp_path_factory.mktemp("gated")
    build_module.build_fmu(REPO / "tests" / "fmus" / "GatedSource.py", d, light=True)
    (d / "gated.yaml").write_text(textwrap.dedent("""\
        system: gated
        experiment: {start: 0.0, stop: 0.01, step: 0.001}
        components:
          src: {fmu: GatedSource.fmu}
        connections: []
        record: [src.y]
        """))
    return d / "gated.yaml"


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=lambda s: s.name)
def test_simulate_interrupted_in_an_fmu_step_is_not_a_failed_run(tmp_path, gated_system, sig):
    """The KeyboardInterrupt raised inside a pythonfmu FMU's doStep becomes that FMU's
    error; simulate still ends as interrupted (130), and writes no run file."""
    gate, out = tmp_path / "gate", tmp_path / "run.mcap"
    env = cli_env()
    env["TOY_GATE"] = str(gate)
    proc = subprocess.Popen([sys.executable, "-m", "taylor_npc.cli", "simulate",
                             str(gated_system), "--out", str(out)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    poll(lambda: Path(f"{gate}.started").exists() or proc.poll() is not None, GUARD_S,
         what="the FMU's first step")
    os.kill(proc.pid, sig)
    _, err = proc.communicate(timeout=GUARD_S)
    assert proc.returncode == 130, err
    why = "" if sig == signal.SIGINT else f" ({sig.name})"
    assert err.strip().splitlines() == [f"taylor-npc simulate: interrupted{why}"]
    assert not out.exists()
    # Ungated, the same system runs to its end.
    ok = subprocess.run([sys.executable, "-m", "taylor_npc.cli", "simulate", str(gated_system),
                         "--out", str(out), "--quiet"], env=cli_env(), capture_output=True,
                        text=True, timeout=GUARD_S)
    assert ok.returncode == 0 and out.is_file(), ok.stderr

"""Running a study: plan, execute locally or on Dask, archive, resume.

Output folder layout
--------------------
::

    DIR/study.yaml        copy of the study file
    DIR/manifest.json     the study index: every planned run, its status and metrics
    DIR/summary.csv       one row per run: id, status, design values, metrics
    DIR/runs/<id>.mcap    one archive per finished run (ok or failed)

The run files are the source of truth. A run is finished when ``runs/<id>.mcap``
exists under its final name (it is renamed there only when complete); on a restart the
runner reads the ``run`` record of every such file, skips those runs, deletes temporary
files left by a killed writer and runs the rest. ``manifest.json`` and ``summary.csv``
are rewritten from the files. A run id is the hash of the system's identity, its FMU
hashes, the complete parameter values and the seed, so the same case gets the same id
on any machine and under any executor.
"""

from __future__ import annotations

import csv
import fcntl
import hashlib
import io
import json
import math
import os
import sys
import time
import traceback
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import IO, Any, Iterator, Mapping

import numpy as np

from ..archive import runs as archive
from ..common.limits import RUN_TIMEOUT_S
from ..common.records import RunFailure, RunResult, canonical_json, jsonable
from ..fmi.description import fmu_model_description, fmu_sha256
from .backends import resolve_system, run_case
from .designs import expand_design
from .metrics import compute_metrics
from .schema import Study
from .workers import StorageFault, WorkerPool, set_parent_death_signal

__all__ = ["PlannedRun", "RunTask", "StudyOutcome", "plan_runs", "run_id", "run_study",
           "execute_run", "StudyDirError", "ExecutorError", "StorageError"]

RUNS_SUBDIR = "runs"
MANIFEST = "manifest.json"
SUMMARY = "summary.csv"


class StudyDirError(Exception):
    """The output folder cannot be used (locked by another runner, not a folder)."""


class ExecutorError(Exception):
    """The executor cannot be used (a Dask scheduler that does not answer)."""


class StorageError(Exception):
    """Writing to the output folder failed (disk full, read-only, ...): one line naming
    the path and the OS error. Runs not written stay pending; a rerun completes them."""


def run_id(identity: Mapping[str, Any], fmu_hashes: Mapping[str, str],
           parameters: Mapping[str, float], seed: int) -> str:
    """Deterministic id of a run from its content.

    Parameters
    ----------
    identity : mapping
        The system's identity (:meth:`System.identity`).
    fmu_hashes : mapping of str to str
        SHA-256 of each FMU, by instance name.
    parameters : mapping of str to float
        The complete parameter values.
    seed : int

    Returns
    -------
    str
        20 hex digits of a SHA-256 over the canonical JSON of the four.
    """
    content = {"system": identity, "fmus": dict(fmu_hashes),
               "parameters": {k: float(v) for k, v in parameters.items()}, "seed": int(seed)}
    return hashlib.sha256(canonical_json(content).encode()).hexdigest()[:20]


@dataclass(frozen=True)
class PlannedRun:
    """One run of a study, before it runs.

    Attributes
    ----------
    id : str
    parameters : dict of str to float
        Complete values: system defaults, then the study's fixed values, then the case.
    study_set : dict of str to float
        Only what the study set (fixed values and the case).
    labels : dict
        The design's values per key, as written (group level names).
    seed : int
    """

    id: str
    parameters: dict[str, float]
    study_set: dict[str, float]
    labels: dict[str, Any]
    seed: int


def plan_runs(study: Study) -> list[PlannedRun]:
    """Every distinct run of a study, in design order (duplicates dropped)."""
    defaults = study.system.parameters()
    fmu_hashes = _fmu_hashes(study)
    out, seen = [], set()
    for case in expand_design(study.design, study.groups, study.seed):
        set_values = {**study.parameters, **case.parameters}
        full = {**{k: float(v) for k, v in defaults.items()}, **set_values}
        seed = case.seed if case.seed is not None else study.seed
        rid = run_id(study.system.identity(), fmu_hashes, full, seed)
        if rid in seen:
            continue
        seen.add(rid)
        out.append(PlannedRun(rid, full, set_values, dict(case.labels), seed))
    return out


_HASHES: dict[tuple[str, int, int], str] = {}


def _fmu_hashes(study: Study) -> dict[str, str]:
    out = {}
    for name, p in sorted(study.system.fmus().items()):
        st = os.stat(p)
        key = (str(Path(p).resolve()), st.st_mtime_ns, st.st_size)
        if key not in _HASHES:  # the index is rewritten every second: hash each file once
            _HASHES[key] = fmu_sha256(p)
        out[name] = _HASHES[key]
    return out


@dataclass
class RunTask:
    """Everything a worker needs for one run; plain data, picklable."""

    run: PlannedRun
    system_spec: Any
    base_dir: str
    metrics: dict[str, Any]
    out_path: str
    study_record: dict[str, str]
    provenance: dict[str, str]
    attachments: dict[str, tuple[str, bytes]]


_SYSTEM_CACHE: dict[str, Any] = {}


def _system_for(spec: Any, base_dir: str) -> Any:
    key = canonical_json({"spec": spec, "base": base_dir})
    if key not in _SYSTEM_CACHE:
        _SYSTEM_CACHE[key] = resolve_system(spec, Path(base_dir))
    return _SYSTEM_CACHE[key]


def _first_nonfinite(result: RunResult) -> str | None:
    for name, a in result.signals.items():
        bad = ~np.isfinite(a)
        if bad.any():
            i = int(np.argmax(bad.reshape(a.shape[0], -1).any(axis=1)))
            return f"diverged: {name} is {a.reshape(a.shape[0], -1)[i].tolist()} at t = {result.t[i]:g} s"
    return None


def _failed_metrics(specs: Mapping[str, Any]) -> dict[str, float]:
    """Metrics of a failed run: NaN, and 0 for every met_limits flag.

    A failed run's partial signals are archived, but metrics over them would make a
    run that diverged at t = 0.5 s look like a good one in a sweep.
    """
    return {k: (0.0 if s["type"] == "met_limits" else math.nan) for k, s in specs.items()}


def execute_run(task: RunTask) -> dict[str, Any]:
    """Run one case and archive it: the function every executor calls.

    Parameters
    ----------
    task : RunTask

    Returns
    -------
    dict
        The outcome: id, status, error, metrics, timings, file.

    Notes
    -----
    A failure of the simulation or of a metric is recorded (status ``failed``, with its
    reason) in the run's file; only a failure to write the file propagates.
    """
    run = task.run
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    status, error, result = "ok", "", None
    try:
        system = _system_for(task.system_spec, task.base_dir)
        timings["setup_s"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        try:
            result = run_case(system, run.parameters, run.seed)
        finally:
            timings["simulate_s"] = time.perf_counter() - t1
        reason = _first_nonfinite(result)
        if reason:
            status, error = "failed", reason
    except RunFailure as exc:
        status, error, result = "failed", exc.reason, exc.partial
        if result is not None:
            result.info["partial"] = True
    except Exception as exc:  # any error of the simulation is this run's result
        status, error = "failed", f"{type(exc).__name__}: {exc}"
        tb = traceback.extract_tb(exc.__traceback__)
        if tb:
            error += f" ({Path(tb[-1].filename).name}:{tb[-1].lineno})"
    t2 = time.perf_counter()
    metrics = _failed_metrics(task.metrics)
    if status == "ok":
        try:
            metrics = compute_metrics(task.metrics, result)
        except Exception as exc:
            status, error = "failed", f"metric: {type(exc).__name__}: {exc}"
    timings["metrics_s"] = time.perf_counter() - t2
    record = {
        "id": run.id,
        "status": status,
        "error": error,
        "seed": str(run.seed),
        "parameters": canonical_json(run.parameters),
        "labels": canonical_json(run.labels),
        "metrics": canonical_json(metrics),
        "metric_specs": canonical_json(task.metrics),
        "timings": canonical_json(timings),
        "info": json.dumps(jsonable(result.info if result is not None else {}),
                           sort_keys=True, default=str),
        "host": os.uname().nodename,
        "pid": str(os.getpid()),
        # The process that started this one: the runner for a local worker, the Dask
        # worker for a run on a cluster (each executes in a child, see
        # execute_run_limited).
        "parent_pid": str(os.getppid()),
    }
    write_s = archive.write_run(
        task.out_path, result,
        {"study": task.study_record, "run": record, "provenance": task.provenance},
        task.attachments,
    )
    timings["write_s"] = write_s
    timings["total_s"] = time.perf_counter() - t0
    return {"id": run.id, "status": status, "error": error, "metrics": metrics,
            "timings": timings, "file": Path(task.out_path).name}


# --- progress and tables ----------------------------------------------------------------


class Progress:
    """A one-line progress bar on a terminal, periodic lines otherwise."""

    def __init__(self, total: int, already: int, stream: IO[str] | None) -> None:
        self.total, self.already, self.stream = total, already, stream
        self.done = self.failed = 0
        self.t0 = time.monotonic()
        self.tty = bool(stream is not None and getattr(stream, "isatty", lambda: False)())
        self._last_line = -1.0
        self._printed_done = False

    def update(self, ok: bool, final: bool = False) -> None:
        if not final:
            self.done += 1
            self.failed += 0 if ok else 1
        if self.stream is None or (final and self._printed_done):
            return
        now = time.monotonic()
        todo = self.total - self.already
        finished = self.already + self.done
        if not self.tty and not final and now - self._last_line < 2.0 and self.done < todo:
            return
        self._last_line = now
        elapsed = now - self.t0
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = (todo - self.done) / rate if rate > 0 else math.inf
        width = 30
        filled = int(width * finished / self.total) if self.total else width
        bar = "#" * filled + "-" * (width - filled)
        eta_s = "--:--" if not math.isfinite(eta) else f"{int(eta) // 60:d}:{int(eta) % 60:02d}"
        line = (f"[{bar}] {finished}/{self.total} runs done, {self.failed} failed, "
                f"{rate:.2f} runs/s, ETA {eta_s}")
        self._printed_done = self.done == todo
        if self.tty:
            self.stream.write("\r" + line + ("\n" if final or self.done == todo else ""))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return f"{v:.4g}"
    return str(v)


def format_table(rows: list[dict[str, Any]], columns: list[str], max_rows: int = 40) -> str:
    """A plain-text table; long tables show their head and tail."""
    shown = rows if len(rows) <= max_rows else rows[: max_rows // 2] + rows[-max_rows // 2:]
    cells = [[_fmt(r.get(c, "")) for c in columns] for r in shown]
    widths = [max([len(c)] + [len(row[i]) for row in cells]) for i, c in enumerate(columns)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths)),
             "  ".join("-" * w for w in widths)]
    for k, row in enumerate(cells):
        if len(rows) > max_rows and k == max_rows // 2:
            lines.append(f"... {len(rows) - max_rows} more rows in {SUMMARY} ...")
        lines.append("  ".join(c.ljust(w) for c, w in zip(row, widths)))
    return "\n".join(lines)


# --- the study index --------------------------------------------------------------------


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


def _atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_name(archive.TMP_PREFIX + path.name)
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def _summary_columns(study: Study, runs: list[dict[str, Any]]) -> tuple[list[str], list[str]]:
    keys: list[str] = []
    for r in runs:
        for k in list(r["labels"]) + list(r["parameters"]):
            if k not in keys:
                keys.append(k)
    return keys, list(study.metrics)


def write_index(study: Study, out_dir: Path, runs: list[dict[str, Any]]) -> None:
    """Write ``manifest.json`` and ``summary.csv`` for the given run entries."""
    manifest = {
        "study": study.name,
        "description": study.description,
        "study_file": str(study.path),
        "study_sha256": hashlib.sha256(study.text.encode()).hexdigest(),
        "system": study.system.identity(),
        "fmu_sha256": _fmu_hashes(study),
        "metrics": study.metrics,
        "updated": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "counts": {s: sum(r["status"] == s for r in runs) for s in ("ok", "failed", "pending")},
        "runs": runs,
    }
    _atomic_write_text(out_dir / MANIFEST, json.dumps(jsonable(manifest), indent=1,
                                                      allow_nan=False) + "\n")
    keys, metric_names = _summary_columns(study, runs)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["run_id", "status"] + keys + ["seed"] + metric_names + ["wall_s", "error", "file"])
    for r in runs:
        vals = [r["labels"].get(k, r["parameters"].get(k, "")) for k in keys]
        mets = [_fmt_csv(r["metrics"].get(m, "")) for m in metric_names]
        w.writerow([r["id"], r["status"]] + [_fmt_csv(v) for v in vals] + [r["seed"]] + mets
                   + [_fmt_csv(r["timings"].get("total_s", "")), r["error"], r["file"]])
    _atomic_write_text(out_dir / SUMMARY, buf.getvalue())


def _fmt_csv(v: Any) -> Any:
    return repr(v) if isinstance(v, float) else v


def _entry(run: PlannedRun, status: str = "pending", error: str = "",
           metrics: Mapping[str, float] | None = None,
           timings: Mapping[str, float] | None = None) -> dict[str, Any]:
    return {"id": run.id, "status": status, "error": error, "seed": run.seed,
            "labels": dict(run.labels), "parameters": dict(run.study_set),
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


def _start_time(pid: int) -> str | None:
    """Start time of a process (clock ticks since boot, /proc/PID/stat field 22); None
    when there is no such process. Compared with the recorded one, so that a new process
    that got a dead runner's pid is not taken for it."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[1].split()[19]


class _Lock:
    """Exclusive lock on an output folder, so that two runners never share one.

    ``DIR/.lock`` holds ``flock`` for as long as the runner lives, and says who holds
    it: host, pid and that process's start time. When the lock is held but its recorded
    owner is gone (a process left behind by a runner that was killed), the lock file is
    replaced by a new one, which the orphan does not hold: the folder is taken over.
    """

    def __init__(self, out_dir: Path) -> None:
        self.path = out_dir / ".lock"
        for _ in range(5):
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                owner = self._owner(fd)
                # A runner that has just taken the lock writes its record right after;
                # look again for a moment before taking a held lock from a dead owner.
                for _ in range(5):
                    if owner is None or not self._gone(owner):
                        break
                    time.sleep(0.05)
                    owner = self._owner(fd)
                os.close(fd)
                if owner is None or not self._gone(owner):
                    who = (f" (pid {owner['pid']} on {owner['host']})" if owner else "")
                    raise StudyDirError(f"{out_dir} is in use by another taylor-npc run{who}") from None
                self._replace()
                continue
            if os.fstat(fd).st_ino != os.stat(self.path).st_ino:
                os.close(fd)  # replaced by another runner taking over meanwhile: retry
                continue
            self.fd = fd
            me = {"host": os.uname().nodename, "pid": os.getpid(),
                  "start": _start_time(os.getpid())}
            os.ftruncate(fd, 0)
            os.pwrite(fd, (json.dumps(me) + "\n").encode(), 0)
            return
        raise StudyDirError(f"{out_dir}: could not take the lock {self.path}")

    @staticmethod
    def _owner(fd: int) -> dict[str, Any] | None:
        try:
            rec = json.loads(os.pread(fd, 4096, 0).decode() or "null")
            return rec if isinstance(rec, dict) and "pid" in rec else None
        except (ValueError, OSError):
            return None

    @staticmethod
    def _gone(owner: dict[str, Any]) -> bool:
        if owner.get("host") != os.uname().nodename:
            return False  # another machine's process: cannot tell, so it is alive
        try:
            started = _start_time(int(owner["pid"]))
        except (TypeError, ValueError):
            return False
        return started is None or started != owner.get("start")

    def _replace(self) -> None:
        tmp = self.path.with_name(f".lock.{os.getpid()}")
        tmp.write_text("")
        os.replace(tmp, self.path)

    def release(self) -> None:
        fcntl.flock(self.fd, fcntl.LOCK_UN)
        os.close(self.fd)


# --- executors --------------------------------------------------------------------------

Outcome = dict[str, Any]


def _died(task: RunTask, reason: str) -> Outcome:
    """Record a run whose worker died: a file with status failed and no signals."""
    record = {"id": task.run.id, "status": "failed", "error": reason,
              "seed": str(task.run.seed), "parameters": canonical_json(task.run.parameters),
              "labels": canonical_json(task.run.labels),
              "metrics": canonical_json(_failed_metrics(task.metrics)),
              "metric_specs": canonical_json(task.metrics),
              "timings": "{}", "info": "{}"}
    archive.write_run(task.out_path, None, {"study": task.study_record, "run": record,
                                            "provenance": task.provenance}, task.attachments)
    return {"id": task.run.id, "status": "failed", "error": reason,
            "metrics": archive.decode_run_record(record)["metrics"], "timings": {},
            "file": Path(task.out_path).name}


def _run_local(tasks: list[RunTask], workers: int, timeout: float,
               lock_fd: int) -> Iterator[Outcome | None]:
    """Local worker processes (:class:`~taylor_npc.studies.workers.WorkerPool`).

    A worker that dies (segfault in an FMU, os._exit, out of memory) takes only the run
    it was executing with it, which is recorded failed; so does a run past ``timeout``.
    """
    pool = WorkerPool(_mp_context(), workers, execute_run, _one_blas_thread, _died,
                      timeout=timeout, close_fds=(lock_fd,))
    yield from pool.run(tasks)


_BLAS_LIMIT: Any = None


def _one_blas_thread() -> None:
    """Worker initializer: one BLAS thread per worker process.

    The runs multiply 8 x 8 matrices at most; with OpenBLAS's default of one thread
    per core, N workers on N cores oversubscribe the machine and a co-simulated run
    took 1.7 times as long with two workers as alone (benchmarks/study_throughput.py:
    speed-up 1.19x, 1.87x with this limit). Dask's nanny sets the same limit for its
    workers through the environment.
    """
    global _BLAS_LIMIT
    from threadpoolctl import threadpool_limits

    _BLAS_LIMIT = threadpool_limits(limits=1)


def _mp_context() -> Any:
    """fork when this process has a single thread, else spawn.

    A forked worker starts at once and sees the runner exactly as it is (environment,
    working folder, sys.path, imported modules); forking a process with other threads
    (a Dask client, a test's LocalCluster) can deadlock the child, so then the workers
    are spawned (about a second per pool to import the package). A fork server is not
    used: it keeps the environment of the first study a process runs.
    """
    import multiprocessing as mp
    import threading

    if "fork" in mp.get_all_start_methods() and threading.active_count() == 1:
        return get_context("fork")
    return get_context("spawn")


def execute_run_limited(task: RunTask, timeout: float) -> Outcome:
    """:func:`execute_run` in a child process killed after ``timeout`` seconds.

    What a Dask worker calls: a thread of a Dask worker cannot be interrupted, so a run
    that hangs would hold the worker forever. The child is a fresh interpreter (a Dask
    worker is a daemon process, which multiprocessing does not let have children); it
    gets the task on stdin and sends the outcome back on stdout, both pickled.
    """
    import pickle
    import subprocess

    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
    proc = subprocess.Popen([sys.executable, "-m", "taylor_npc.studies.runner", "--worker"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=env)
    try:
        proc.stdin.write(pickle.dumps(task))
        proc.stdin.close()
        proc.stdin = None  # communicate() would flush it
        # The limit counts from when the child has imported everything and read the
        # task: starting an interpreter on a loaded node is not the run's time.
        ready = proc.stdout.readline()
        try:
            out, err = proc.communicate(timeout=timeout if timeout > 0 else None)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            return _died(task, f"timed out after {timeout:g} s "
                               "(executor.run_timeout, --run-timeout)")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    if ready != b"ready\n" or proc.returncode != 0 or not out:
        tail = err.decode(errors="replace").strip().splitlines()[-1:] or [""]
        return _died(task, f"worker process died while running this case "
                           f"(exit code {proc.returncode}) {tail[0]}".strip())
    kind, body = pickle.loads(out)
    if kind == "storage":
        raise StorageFault(body)
    return body if kind == "ok" else _died(task, f"runner error: {body}")


def _worker_subprocess() -> int:
    """``python -m taylor_npc.studies.runner --worker``: one pickled task, stdin -> stdout."""
    import pickle

    set_parent_death_signal()
    task = pickle.loads(sys.stdin.buffer.read())
    _one_blas_thread()
    sys.stdout.buffer.write(b"ready\n")
    sys.stdout.buffer.flush()
    try:
        msg: tuple[str, Any] = ("ok", execute_run(task))
    except OSError as exc:
        msg = ("storage", f"{exc.filename or task.out_path}: {exc.strerror or exc}")
    except Exception as exc:  # noqa: BLE001 - this run's result
        msg = ("error", f"{type(exc).__name__}: {exc}")
    sys.stdout.buffer.write(pickle.dumps(msg))
    return 0


def _quiet_distributed() -> None:
    """Dask's own log lines (connection retries, worker restarts) are not ours to print."""
    import logging

    for name in ("distributed", "distributed.client", "distributed.comm", "tornado", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


def connect_dask(scheduler: str, timeout_s: float = 5.0) -> Any:
    """A Dask client, or :class:`ExecutorError` with one line after ``timeout_s``."""
    _quiet_distributed()
    from distributed import Client

    try:
        return Client(scheduler, set_as_default=False, timeout=timeout_s)
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        raise ExecutorError(f"cannot reach the Dask scheduler at {scheduler}: "
                            f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None


def _run_dask(tasks: list[RunTask], client: Any, timeout: float) -> Iterator[Outcome]:
    from distributed import as_completed

    try:
        by_key = {}
        futures = []
        for t in tasks:
            fut = client.submit(execute_run_limited, t, timeout,
                                key=f"taylor-npc-run-{t.run.id}", pure=False)
            by_key[fut.key] = t
            futures.append(fut)
        try:
            for fut in as_completed(futures, loop=client.loop):
                t = by_key[fut.key]
                if fut.status == "finished":
                    yield fut.result()
                else:
                    exc = fut.exception()
                    name = type(exc).__name__
                    if isinstance(exc, StorageFault):
                        raise exc
                    if name == "KilledWorker":
                        yield _died(t, "Dask worker died while running this case "
                                       "(KilledWorker)")
                    else:
                        yield _died(t, f"runner error: {name}: {exc}")
        finally:
            client.cancel(futures)
    finally:
        pass


# --- the runner -------------------------------------------------------------------------


def run_study(
    study: Study,
    out_dir: str | Path,
    workers: int | None = None,
    scheduler: str | None = None,
    retry_failed: bool = False,
    stream: IO[str] | None = sys.stderr,
    run_timeout: float | None = None,
) -> StudyOutcome:
    """Run every unfinished run of a study and archive it in ``out_dir``.

    Parameters
    ----------
    study : Study
        A validated study (:func:`taylor_npc.studies.schema.load_study`).
    out_dir : str or Path
        Output folder; created if missing. Finished runs in it are not run again.
    workers : int, optional
        Local worker processes; default the study's ``executor.workers``, else the
        number of CPUs.
    scheduler : str, optional
        Address of a Dask distributed scheduler; default the study's
        ``executor.scheduler``. When set, runs go to that cluster (``out_dir`` must
        then be on a file system the workers share).
    retry_failed : bool
        Run the runs recorded as failed again.
    stream : text stream or None
        Where the progress bar goes; None for silence.
    run_timeout : float, optional
        Wall-clock seconds per run, 0 for no limit; default the study's
        ``executor.run_timeout``, else :data:`taylor_npc.common.limits.RUN_TIMEOUT_S`.

    Returns
    -------
    StudyOutcome

    Raises
    ------
    StudyDirError
        The folder cannot be used (found before any run: nothing is run).
    ExecutorError
        The Dask scheduler does not answer (found before anything is written).
    StorageError
        A write failed during the study; every run not written stays pending.
    KeyboardInterrupt
        On SIGINT, SIGTERM or SIGHUP: the runs in flight are stopped and stay pending.
    """
    t_start = time.monotonic()
    out_dir = Path(out_dir)
    timeout = float(run_timeout if run_timeout is not None
                    else study.executor.get("run_timeout", RUN_TIMEOUT_S))
    scheduler = scheduler or study.executor.get("scheduler")
    plan = plan_runs(study)
    client = connect_dask(scheduler) if scheduler else None  # before anything is written
    try:
        runs_dir = _prepare_dir(out_dir)
        lock = _Lock(out_dir)
    except BaseException:
        if client is not None:
            client.close()
        raise
    previous = _stop_signals_interrupt()
    try:
        try:
            return _run_locked(study, plan, out_dir, runs_dir, lock, client, workers,
                               retry_failed, stream, timeout, t_start)
        except OSError as exc:
            raise StorageError(_os_error_line(exc, out_dir)) from None
        except StorageFault as exc:
            raise StorageError(str(exc)) from None
    finally:
        _restore_signals(previous)
        lock.release()
        if client is not None:
            client.close()


def _os_error_line(exc: OSError, fallback: Path) -> str:
    return f"{exc.filename or fallback}: {exc.strerror or exc}"


def _prepare_dir(out_dir: Path) -> Path:
    """Create the output folder and check it can be written, before any run.

    Raises
    ------
    StudyDirError
        With one line naming the path and the OS error.
    """
    runs_dir = out_dir / RUNS_SUBDIR
    for p in [*reversed(out_dir.parents), out_dir, runs_dir]:
        if p.exists() and not p.is_dir():
            raise StudyDirError(f"{p} exists and is not a folder")
    try:
        runs_dir.mkdir(parents=True, exist_ok=True)
        for d in (out_dir, runs_dir):
            probe = d / f"{archive.TMP_PREFIX}probe-{os.getpid()}"
            with open(probe, "wb") as f:
                f.write(b"taylor-npc")
            probe.unlink()
    except OSError as exc:
        raise StudyDirError(_os_error_line(exc, out_dir)) from None
    return runs_dir


class _Stop(KeyboardInterrupt):
    """SIGTERM or SIGHUP, handled like Ctrl-C."""


def _stop_signals_interrupt() -> dict[int, Any]:
    """SIGTERM and SIGHUP raise KeyboardInterrupt in the runner (main thread only)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return {}

    def handler(signum: int, frame: Any) -> None:
        raise _Stop(signal.Signals(signum).name)

    previous = {}
    for sig in (signal.SIGTERM, signal.SIGHUP):
        previous[sig] = signal.signal(sig, handler)
    return previous


def _restore_signals(previous: dict[int, Any]) -> None:
    import signal

    for sig, h in previous.items():
        signal.signal(sig, h)


def _run_locked(study: Study, plan: list[PlannedRun], out_dir: Path, runs_dir: Path,
                lock: _Lock, client: Any, workers: int | None, retry_failed: bool,
                stream: IO[str] | None, timeout: float, t_start: float) -> StudyOutcome:
    study_copy = out_dir / "study.yaml"
    if not study_copy.exists() or study_copy.read_text(encoding="utf-8") != study.text:
        _atomic_write_text(study_copy, study.text)
    finished = scan_finished(runs_dir)
    foreign = set(finished) - {r.id for r in plan}
    if foreign and stream is not None:
        stream.write(f"note: {runs_dir} also holds {len(foreign)} runs that are not part of "
                     f"this study; they are kept and left out of its index\n")
    entries: dict[str, dict[str, Any]] = {}
    todo: list[PlannedRun] = []
    for r in plan:
        rec = finished.get(r.id)
        if rec is None or (retry_failed and rec["status"] == "failed"):
            entries[r.id] = _entry(r)
            todo.append(r)
        else:
            metrics = rec.get("metrics")
            if rec.get("metric_specs") != canonical_json(study.metrics):
                # The study's metrics changed since this run: compute them again
                # from its archived signals; the simulation is not repeated.
                metrics = _metrics_from_file(study, runs_dir / f"{r.id}.mcap",
                                             rec["status"])
            entries[r.id] = _entry(r, rec["status"], rec.get("error", ""),
                                   metrics, rec.get("timings"))
    ordered = lambda: [entries[r.id] for r in plan]  # noqa: E731
    write_index(study, out_dir, ordered())

    tasks = _make_tasks(study, todo, runs_dir)
    progress = Progress(len(plan), len(plan) - len(todo), stream)
    workers = workers or study.executor.get("workers") or os.cpu_count() or 1
    if tasks:
        it = (_run_dask(tasks, client, timeout) if client is not None
              else _run_local(tasks, max(1, min(int(workers), len(tasks))), timeout, lock.fd))
        last_index = time.monotonic()
        clean = False
        try:
            for out in it:
                if out is not None:
                    e = entries[out["id"]]
                    e.update(status=out["status"], error=out["error"], metrics=out["metrics"],
                             timings=out["timings"])
                    progress.update(out["status"] == "ok")
                if time.monotonic() - last_index > 1.0:  # at least every 2 s while waiting
                    write_index(study, out_dir, ordered())
                    last_index = time.monotonic()
            clean = True
        finally:
            try:
                write_index(study, out_dir, ordered())
            except OSError:
                if clean:
                    raise  # otherwise the error on its way out says what happened
        progress.update(True, final=True)
    elif stream is not None:
        stream.write(f"nothing to run: all {len(plan)} runs of {study.name!r} are in "
                     f"{out_dir} ({sum(e['status'] == 'failed' for e in entries.values())}"
                     " failed; --retry-failed runs those again)\n")
    return StudyOutcome(ordered(), len(tasks), time.monotonic() - t_start, out_dir)


def _metrics_from_file(study: Study, path: Path, status: str) -> dict[str, float]:
    if status != "ok":
        return _failed_metrics(study.metrics)
    arch = archive.read_run(path)
    try:
        return compute_metrics(study.metrics, RunResult(arch.t, arch.signals))
    except Exception:
        return _failed_metrics(study.metrics)


def _make_tasks(study: Study, todo: list[PlannedRun], runs_dir: Path) -> list[RunTask]:
    fmus = study.system.fmus()
    hashes = _fmu_hashes(study)
    attachments: dict[str, tuple[str, bytes]] = {
        study.path.name: ("application/yaml", study.text.encode("utf-8"))}
    for name, p in sorted(fmus.items()):
        attachments[f"{name}/modelDescription.xml"] = ("application/xml",
                                                       fmu_model_description(p))
    study_record = {"name": study.name, "file": study.path.name,
                    "file_sha256": hashlib.sha256(study.text.encode()).hexdigest(),
                    "description": study.description}
    prov = archive.provenance(hashes)
    return [RunTask(r, study.system_spec, str(study.base_dir.resolve()), study.metrics,
                    str(runs_dir / f"{r.id}.mcap"), study_record, prov, attachments)
            for r in todo]


def summary_table(study: Study, outcome: StudyOutcome) -> str:
    """The terminal summary: one row per run, then the counts."""
    keys, metric_names = _summary_columns(study, outcome.runs)
    labelled = {k for r in outcome.runs for k in r["labels"]}
    members = {p for g in labelled if g in study.groups for p in study.groups[g].parameters}
    # Show what varies (fixed values would repeat on every row), groups by their level.
    varying = [k for k in keys if k not in members]
    varying = [k for k in varying
               if len({json.dumps(r["labels"].get(k, r["parameters"].get(k)), default=str)
                       for r in outcome.runs}) > 1]
    rows = []
    for r in outcome.runs:
        row = {"run": r["id"][:10], "status": r["status"]}
        for k in varying:
            row[k] = r["labels"].get(k, r["parameters"].get(k, ""))
        row.update(r["metrics"])
        row["error"] = (r["error"][:60] + "...") if len(r["error"]) > 60 else r["error"]
        rows.append(row)
    cols = ["run", "status"] + varying + metric_names + (["error"] if outcome.n_failed else [])
    text = format_table(rows, cols)
    text += (f"\n{len(outcome.runs)} runs: {outcome.n_ok} ok, {outcome.n_failed} failed; "
             f"{outcome.executed} executed now in {outcome.wall_s:.1f} s. "
             f"Results in {outcome.out_dir}/{SUMMARY}")
    return text



if __name__ == "__main__" and sys.argv[1:] == ["--worker"]:
    sys.exit(_worker_subprocess())

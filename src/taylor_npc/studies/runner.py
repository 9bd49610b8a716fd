"""Running a study: plan, execute locally or on Dask, archive, resume.

An ``optimize`` design is one branch: :mod:`~taylor_npc.studies.optimize` asks
Optuna for trials and runs them on the same executors, archive, lock and index.

The parts, one module each: :mod:`~taylor_npc.studies.plan` (the runs and their
content-derived ids), :mod:`~taylor_npc.studies.execute` (one run, executed and
archived), :mod:`~taylor_npc.studies.local_executor` and
:mod:`~taylor_npc.studies.dask_executor` (where the runs execute),
:mod:`~taylor_npc.studies.index` (``manifest.json``, ``summary.csv``),
:mod:`~taylor_npc.studies.lock` (one runner per output folder) and
:mod:`~taylor_npc.studies.progress` (what is printed). This module puts them together.

On a restart the runner reads the ``run`` record of every finished run file, skips
those runs, deletes temporary files left by a killed writer and runs the rest
(:func:`~taylor_npc.studies.index.scan_finished`).
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from pathlib import Path
from typing import IO, Any, Iterator

from ..archive import runs as archive
from ..common.collector import frozen_heap
from ..common.files import read_regular
from ..common.limits import RUN_TIMEOUT_S
from ..common.records import RunResult, canonical_json
from ..common.paths import path_problem, short_path
from ..common.wording import plural
from ..fmi.description import fmu_model_description
from .dask_executor import connect_dask, execute_run_limited, run_dask
from .errors import ExecutorError, StorageError, StudyDirError
from .execute import RunTask, execute_run, failed_metrics, seed_system
from .index import (RUNS_SUBDIR, RunIndex, StudyOutcome, atomic_write_text, entry,
                    kept_timings, previous_timings, scan_finished)
from .local_executor import LocalPool, started_pool
from .lock import OutputLock
from .metrics import compute_metrics
from .optimize import is_optimization, run_optimization
from .designs import design_size
from .plan import PlannedRun, base_parameters, plan_runs, run_id
from .progress import Progress, summary_table
from .schema import Study
from .workers import StorageFault, WorkerPool
from ..common.interrupts import reached, restore_signals, stop_signals_interrupt

__all__ = ["PlannedRun", "RunTask", "StudyOutcome", "plan_runs", "run_id", "run_study",
           "execute_run", "execute_run_limited", "summary_table", "StudyDirError",
           "ExecutorError", "StorageError"]


def run_study(
    study: Study,
    out_dir: str | Path,
    workers: int | None = None,
    scheduler: str | None = None,
    retry_failed: bool = False,
    stream: IO[str] | None = sys.stderr,
    run_timeout: float | None = None,
    allow_other_studies: bool = False,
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
    allow_other_studies : bool
        Run even when ``out_dir`` holds runs of another study (another ``study:`` name);
        refused otherwise. Runs of an earlier version of this study are always allowed.

    Returns
    -------
    StudyOutcome

    Raises
    ------
    StudyDirError
        The folder cannot be used (not a folder, a path too long, locked by another
        runner, runs of another study): found before any run, nothing is run.
    ExecutorError
        The Dask scheduler does not answer (found before anything is written).
    StorageError
        A write failed during the study; every run not written stays pending.
    KeyboardInterrupt
        On SIGINT, SIGTERM or SIGHUP: the runs in flight are stopped and stay pending.
    """
    # The heap the imports made is out of the runner's collections for the whole call,
    # planning included (a full pass over it fell due while a 1000-run study was
    # planned: 20 of its 41 ms); the workers are forked with it frozen.
    with frozen_heap():
        return _run_study(study, out_dir, workers, scheduler, retry_failed, stream,
                          run_timeout, allow_other_studies)


def _run_study(study: Study, out_dir: str | Path, workers: int | None, scheduler: str | None,
               retry_failed: bool, stream: IO[str] | None, run_timeout: float | None,
               allow_other_studies: bool) -> StudyOutcome:
    t_start = time.monotonic()
    out_dir = Path(out_dir)
    timeout = float(run_timeout if run_timeout is not None
                    else study.executor.get("run_timeout", RUN_TIMEOUT_S))
    scheduler = scheduler or study.executor.get("scheduler")
    previous = stop_signals_interrupt()  # a library caller gets them as Ctrl-C too
    pool = None
    try:
        reached("planning")
        optimizing = is_optimization(study)
        if not optimizing and not scheduler:
            # the local workers start now and load their FMUs while the runs are planned
            pool = _started_pool(study, workers, timeout)
        plan = [] if optimizing else plan_runs(study)  # an optimisation plans as it goes
        client = connect_dask(scheduler) if scheduler else None  # before anything is written
    except BaseException:
        try:
            if pool is not None:
                pool.close()
        finally:
            restore_signals(previous)
        raise
    lock = None
    try:
        runs_dir = _prepare_dir(out_dir)
        lock = OutputLock(out_dir)
        try:
            if optimizing:
                if not allow_other_studies:
                    _refuse_other_studies(out_dir, _other_studies(
                        study, runs_dir, sorted(scan_finished(runs_dir))))
                execute = _Batches(study, client, workers, timeout, lock)
                try:
                    return run_optimization(
                        study, out_dir, runs_dir, execute,
                        lambda todo: _make_tasks(study, todo, runs_dir),
                        lambda path, status: _metrics_from_file(study, path, status),
                        retry_failed, stream, t_start)
                finally:
                    execute.close()
            return _run_locked(study, plan, out_dir, runs_dir, lock, client, pool,
                               retry_failed, stream, timeout, t_start, allow_other_studies)
        except OSError as exc:
            raise StorageError(_os_error_line(exc, out_dir)) from None
        except StorageFault as exc:
            raise StorageError(str(exc)) from None
    finally:
        try:
            if pool is not None:
                pool.close()
            if lock is not None:
                lock.release()
            if client is not None:
                client.close()
        finally:
            restore_signals(previous)


def _started_pool(study: Study, workers: int | None, timeout: float) -> WorkerPool:
    """The study's local workers, forked before its runs are planned: as many as asked
    (the study's ``executor.workers``, else one per CPU), and no more than its design
    has cases. Each loads the FMUs of the study's first runs while the runner plans
    (:func:`~.local_executor.started_pool`); the system and what its runs read first
    are in the runner's memory before they fork (:func:`~.execute.seed_system`, with
    the values every run starts from, as the planner makes them); the workers read the
    model descriptions and the machine's provenance themselves, in parallel."""
    n = max(1, min(_worker_count(study, workers), design_size(study.design)))
    seed_system(study.system_spec, str(study.base_dir.resolve()), study.system,
                base_parameters(study), warm=False)  # the workers read it while it plans
    return started_pool(n, timeout)


def _worker_count(study: Study, workers: int | None) -> int:
    """Local workers asked for: ``workers``, else the study's ``executor.workers``, else
    one per CPU."""
    return int(workers or study.executor.get("workers") or os.cpu_count() or 1)


def _os_error_line(exc: OSError, fallback: Path) -> str:
    return f"{exc.filename or fallback}: {exc.strerror or exc}"


#: Seconds between two writes of the index while the runs go on, at least.
INDEX_EVERY_S = 2.0

#: Bytes of the longest name written under DIR/runs/: ``.tmp-<id>.mcap.<pid>-<n>`` while a
#: run file is written, ``<id>.mcap.unreadable`` (ids are 20 hex digits), with room.
DEEPEST_RUN_FILE = 64


def _prepare_dir(out_dir: Path) -> Path:
    """Create the output folder and check it can be written, before any run.

    Raises
    ------
    StudyDirError
        With one line naming the path and the OS error.
    """
    runs_dir = out_dir / RUNS_SUBDIR
    problem = path_problem(runs_dir, deepest=DEEPEST_RUN_FILE)
    if problem is not None:
        raise StudyDirError(f"{short_path(out_dir)}: {problem}")
    try:
        for p in [*reversed(out_dir.parents), out_dir, runs_dir]:
            if p.exists() and not p.is_dir():
                raise StudyDirError(f"{p} exists and is not a folder")
        runs_dir.mkdir(parents=True, exist_ok=True)
        for d in (out_dir, runs_dir):
            probe = d / f"{archive.TMP_PREFIX}probe-{os.getpid()}"
            with open(probe, "wb") as f:
                f.write(b"taylor-npc")
            probe.unlink()
    except OSError as exc:
        raise StudyDirError(_os_error_line(exc, out_dir)) from None
    return runs_dir


def _run_locked(study: Study, plan: list[PlannedRun], out_dir: Path, runs_dir: Path,
                lock: OutputLock, client: Any, pool: WorkerPool | None, retry_failed: bool,
                stream: IO[str] | None, timeout: float, t_start: float,
                allow_other_studies: bool) -> StudyOutcome:
    finished = scan_finished(runs_dir)
    foreign = sorted(set(finished) - {r.id for r in plan})
    others = _other_studies(study, runs_dir, foreign)
    if not allow_other_studies:  # before anything of this study is written
        _refuse_other_studies(out_dir, others)
    if foreign and stream is not None:
        stream.write(f"note: {runs_dir} also holds {plural(len(foreign), 'run')} that "
                     f"{'is' if len(foreign) == 1 else 'are'} not part of this study"
                     + (f" ({len(others)} of another study)" if others else
                        " (of an earlier version of it)")
                     + "; they are kept and left out of its index\n")
    study_copy = out_dir / "study.yaml"
    try:  # a FIFO or a device in its place is refused unread, then replaced
        same = read_regular(study_copy).decode("utf-8") == study.text
    except (OSError, UnicodeDecodeError):
        same = False
    if not same:
        atomic_write_text(study_copy, study.text)
    entries: dict[str, dict[str, Any]] = {}
    todo: list[PlannedRun] = []
    before = previous_timings(out_dir)
    for r in plan:
        rec = finished.get(r.id)
        if rec is None or (retry_failed and rec["status"] == "failed"):
            entries[r.id] = entry(r)
            todo.append(r)
        else:
            metrics = rec.get("metrics")
            if rec.get("metric_specs") != canonical_json(study.metrics):
                # The study's metrics changed since this run: compute them again
                # from its archived signals; the simulation is not repeated.
                metrics = _metrics_from_file(study, runs_dir / f"{r.id}.mcap",
                                             rec["status"])
            entries[r.id] = entry(r, rec["status"], rec.get("error", ""),
                                   metrics, kept_timings(rec.get("timings") or {},
                                                          before.get(r.id, {})))
    ordered = lambda: [entries[r.id] for r in plan]  # noqa: E731
    index = RunIndex(study, out_dir, plan)
    tasks = _make_tasks(study, todo, runs_dir)
    # The first index (every run to do pending) is written as soon as the local workers
    # have their first runs, while they run them; before any run on Dask.
    first_index = not tasks or client is not None
    if first_index:
        index.write(ordered())

    progress = Progress(len(plan), len(plan) - len(todo), stream)
    if tasks:
        reached("pool")
        if client is None:
            pool.close_fds = (lock.fd,)  # a worker forked from now on closes the lock
        it = run_dask(tasks, client, timeout) if client is not None else pool.run(tasks)
        # While the runs go on the index is at most INDEX_EVERY_S old (as often as the
        # pool's heartbeat and a progress line), and takes at most 5 % of the runner's
        # time: it is written on a core the workers need, and the final write is the
        # one that counts.
        last_index, index_every = time.monotonic(), INDEX_EVERY_S
        clean = False
        try:
            for out in it:
                if not first_index:  # the pool's first word: its first runs are handed over
                    first_index = True
                    index.write(ordered())
                if out is not None:
                    index.update(entries[out["id"]], status=out["status"], error=out["error"],
                                 metrics=out["metrics"], timings=out["timings"])
                    progress.update(out["status"] == "ok")
                if time.monotonic() - last_index > index_every:  # heartbeats come every 2 s
                    t_write = time.monotonic()
                    index.write(ordered())
                    last_index = time.monotonic()
                    index_every = max(INDEX_EVERY_S, 20.0 * (last_index - t_write))
            clean = True
        finally:
            try:
                reached("index")
                index.write(ordered())
            except OSError:
                if clean:
                    raise  # otherwise the error on its way out says what happened
        progress.update(True, final=True)
    elif stream is not None:
        stream.write(f"nothing to run: {'the' if len(plan) == 1 else 'all'} "
                     f"{plural(len(plan), 'run')} of {study.name!r} {'is' if len(plan) == 1 else 'are'} in "
                     f"{out_dir} ({sum(e['status'] == 'failed' for e in entries.values())}"
                     " failed; --retry-failed runs those again)\n")
    return StudyOutcome(ordered(), len(tasks), time.monotonic() - t_start, out_dir)


def _refuse_other_studies(out_dir: Path, others: dict[str, str]) -> None:
    """StudyDirError when ``out_dir`` holds runs of other studies (run id -> name)."""
    if others:
        names = ", ".join(repr(n) for n in sorted(set(others.values())))
        raise StudyDirError(f"{out_dir} holds {plural(len(others), 'run')} of another study "
                            f"({names}); use another --out, or --allow-other-studies to "
                            "add this study's runs beside them")


class _Batches:
    """``execute(tasks)`` for batch after batch (an optimisation): on Dask like any
    study; locally on one pool of workers kept from batch to batch."""

    def __init__(self, study: Study, client: Any, workers: int | None, timeout: float,
                 lock: OutputLock) -> None:
        self.client, self.timeout, self.system = client, timeout, study.system
        self.n = _worker_count(study, workers)
        self.lock_fd = lock.fd
        self.local: LocalPool | None = None

    @property
    def early(self) -> bool:
        """Whether a call announces each outcome early, before the run's file is
        written, says when its first runs are handed over, and takes a deque of tasks
        that grows while it runs (the local pool; not Dask)."""
        return self.client is None

    def __call__(self, tasks: list[RunTask]) -> Iterator[Any]:
        if self.client is not None:
            return run_dask(tasks, self.client, self.timeout)
        if self.local is None:
            if tasks:  # the workers are forked now (see seed_system)
                seed_system(tasks[0].system_spec, tasks[0].base_dir, self.system,
                            tasks[0].run.parameters)
            self.local = LocalPool(self.n, self.timeout, self.lock_fd)
        return self.local.run(tasks)

    def close(self) -> None:
        if self.local is not None:
            self.local.close()


def _other_studies(study: Study, runs_dir: Path, ids: list[str]) -> dict[str, str]:
    """Of the runs ``ids`` in ``runs_dir``, those of a study with another name: id -> name.

    A run of this study's name that is not in its plan is from an earlier version of
    it (a value taken out of the design): not foreign in the sense that matters here.
    """
    out = {}
    for i in ids:
        try:
            name = archive.read_run_metadata(runs_dir / f"{i}.mcap").get("study", {}).get("name")
        except Exception:  # noqa: BLE001 - scan_finished read it a moment ago
            name = None
        if name != study.name:
            out[i] = str(name) if name else "unknown"
    return out


def _metrics_from_file(study: Study, path: Path, status: str) -> dict[str, float]:
    if status != "ok":
        return failed_metrics(study.metrics)
    arch = archive.read_run(path)
    try:
        return compute_metrics(study.metrics, RunResult(arch.t, arch.signals))
    except Exception:
        return failed_metrics(study.metrics)


def _make_tasks(study: Study, todo: list[PlannedRun], runs_dir: Path) -> list[RunTask]:
    study_record = {"name": study.name, "file": study.path.name,
                    "file_sha256": hashlib.sha256(study.text.encode()).hexdigest(),
                    "description": study.description}
    common = study_attachment(study, study_record["file_sha256"])
    system_att, system_prov = system_attachment(study.system)
    common.update(system_att)
    base_dir = str(study.base_dir.resolve())
    runs = str(runs_dir)
    # Runs that load the same FMU files share one attachments mapping (the model
    # descriptions are read once per file, not once per run) and one provenance record
    # (the pool sends each to a worker once, by identity: workers.WorkerPool).
    by_files: dict[tuple, tuple[dict[str, tuple[str, bytes]], dict[str, str]]] = {}
    tasks = []
    for r in todo:
        key = tuple(sorted((n, f.path, f.sha256) for n, f in r.fmus.items()))
        if key not in by_files:
            attachments = {**common, **{
                f"{n}/modelDescription.xml": ("application/xml",
                                              fmu_model_description(Path(f.path)))
                for n, f in sorted(r.fmus.items())}}
            prov = {"fmu_sha256": json.dumps(r.fmu_sha256, sort_keys=True),
                    "fmu_files": json.dumps({n: f.path for n, f in r.fmus.items()},
                                            sort_keys=True)}
            if system_prov is not None:
                prov["system_file"] = json.dumps(system_prov, sort_keys=True)
            by_files[key] = (attachments, prov)
        attachments, prov = by_files[key]
        tasks.append(RunTask(r, study.system_spec, base_dir, study.metrics,
                             os.path.join(runs, f"{r.id}.mcap"), study_record, prov,
                             attachments))
    return tasks


#: A study file larger than this is not attached whole to each of its run files: a
#: design generated by a script (50,000 cases, a few MB) would be stored once per run.
STUDY_ATTACH_BYTES = 64 * 1024


def study_attachment(study: Study, sha256: str) -> dict[str, tuple[str, bytes]]:
    """The attachment that records a run's study file: the file itself, by its name;
    for a file over :data:`STUDY_ATTACH_BYTES`, ``study/<name>.json`` naming it instead
    (name, size, sha256, and where its copy is: ``study.yaml`` of the study folder)."""
    data = study.text.encode("utf-8")
    if len(data) <= STUDY_ATTACH_BYTES:
        return {study.path.name: ("application/yaml", data)}
    stub = {"file": study.path.name, "bytes": len(data), "sha256": sha256,
            "copy": "study.yaml",
            "why": f"the study file is {len(data)} bytes, over the {STUDY_ATTACH_BYTES} "
                   "a run file carries whole: its copy is study.yaml in the study folder "
                   "(the same sha256), and this run's parameters are in its run record"}
    return {f"study/{study.path.name}.json":
            ("application/json", (json.dumps(stub, indent=1) + "\n").encode("utf-8"))}


def system_attachment(system: Any) -> tuple[dict[str, tuple[str, bytes]], dict[str, str] | None]:
    """The attachment that records the system a study's runs ran on, and the
    ``system_file`` entry of their provenance (None for a system without a file).

    A system read from a file (``system_file()``, the co-simulation backend) attaches
    that file as resolved, ``system/<name>``; any other attaches its identity (backend,
    preset, every field of the scenario) as ``system/identity.json``.
    """
    path = getattr(system, "system_file", lambda: None)()
    if path is not None:
        data = Path(path).read_bytes()
        return ({f"system/{Path(path).name}": ("application/yaml", data)},
                {"path": str(Path(path).resolve()), "sha256": hashlib.sha256(data).hexdigest()})
    text = json.dumps(system.identity(), sort_keys=True, indent=1, default=str) + "\n"
    return {"system/identity.json": ("application/json", text.encode("utf-8"))}, None

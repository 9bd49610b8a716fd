"""One run of a study, executed and archived: the function every executor calls.

A failure of the simulation or of a metric is this run's result (status ``failed``,
with its reason, in its file); only a failure to write the file, or to unpack an FMU
into the extraction cache (:class:`~taylor_npc.fmi.extraction.ExtractionError`),
propagates: those are storage faults.
"""

from __future__ import annotations

import functools
import json
import math
import os
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from ..archive import runs as archive
from ..common.records import RunFailure, RunResult, canonical_json, jsonable
from ..fmi.extraction import ExtractionError
from .backends import resolve_system, run_case
from .metrics import compute_metrics
from .plan import PlannedRun, run_fmus

__all__ = ["Outcome", "RunTask", "execute_run", "record_died", "failed_metrics", "check_fmus",
           "machine_provenance", "seed_system", "prime_seeded"]

Outcome = dict[str, Any]


@dataclass
class RunTask:
    """Everything a worker needs for one run; plain data, picklable.

    ``provenance`` is the run's own part of the record (``fmu_sha256``, ``fmu_files``,
    ``system_file``); the machine's part (package versions, python, platform) is added
    where the run executes. ``attachments`` are the study file, the system file and
    the model description of each FMU this run loads.
    """

    run: PlannedRun
    system_spec: Any
    base_dir: str
    metrics: dict[str, Any]
    out_path: str
    study_record: dict[str, str]
    provenance: dict[str, str]
    attachments: dict[str, tuple[str, bytes]]


_SYSTEM_CACHE: dict[str, Any] = {}
#: (spec, base_dir, system) of the last run: a local worker receives a study's spec
#: once and every task refers to that same object, so the canonical JSON of the spec
#: (the cache's key) is not written again per run
_LAST_SYSTEM: tuple[Any, str, Any] | None = None


def seed_system(spec: Any, base_dir: str, system: Any,
                parameters: Mapping[str, float] | None = None, warm: bool = True) -> None:
    """Make ``system`` the one :func:`execute_run` uses for tasks of ``spec`` and
    ``base_dir`` in this process and in the worker processes it forks from now on.

    The runner resolved the study's system when it loaded the study (its FMU files are
    the ones the runs were planned with); a forked worker finds that object in its
    copy of the runner's memory instead of reading the system file and every model
    description again (about 40-80 ms per worker, a fifth of a short study's worker
    start). A spawned worker, or one on Dask, resolves the system itself as before.
    The machine's part of the provenance is looked up here too, for the same reason (a
    fork of the runner has its packages; 16-19 ms of a worker's first run), and a
    system with a method ``warm(parameters)`` reads then what a run with
    ``parameters`` needs first (the co-simulated systems: their model descriptions,
    about 50 ms per worker for the arm's three). With ``warm`` false neither is done
    here: workers that prime themselves (:func:`prime_seeded`) do both while the runner
    plans.
    """
    global _SEEDED
    _SYSTEM_CACHE[canonical_json({"spec": spec, "base": base_dir})] = system
    if warm:
        machine_provenance()
        read = getattr(system, "warm", None)
        if read is not None and parameters is not None:
            read(parameters)
    _SEEDED = (system, parameters)


#: (system, parameters) of the last :func:`seed_system`: what :func:`prime_seeded` prepares
_SEEDED: tuple[Any, Mapping[str, float] | None] | None = None


def prime_seeded() -> None:
    """In a worker forked after :func:`seed_system`: make what a run with the seeded
    parameters needs first and keeps (the machine's provenance; a system with a method
    ``prime(parameters)``: the co-simulated ones read their model descriptions and load
    and instantiate their FMUs, 20-50 ms of a worker's first short run), while the
    runner still plans the runs (the pool's ``prime``). Whatever
    fails here is met again, and reported, by the run itself."""
    if _SEEDED is None or _SEEDED[1] is None:
        return
    machine_provenance()
    system, parameters = _SEEDED
    prime = getattr(system, "prime", None)
    if prime is not None:
        prime(parameters)


def _system_for(spec: Any, base_dir: str) -> Any:
    global _LAST_SYSTEM
    last = _LAST_SYSTEM
    if last is not None and last[0] is spec and last[1] == base_dir:
        return last[2]
    key = canonical_json({"spec": spec, "base": base_dir})
    if key not in _SYSTEM_CACHE:
        _SYSTEM_CACHE[key] = resolve_system(spec, Path(base_dir))
    _LAST_SYSTEM = (spec, base_dir, _SYSTEM_CACHE[key])
    return _SYSTEM_CACHE[key]


#: resolved path by (path as the system names it, and the device, inode, size and
#: modification time of the file it leads to): resolving walks every component of the
#: path (an lstat each), the stat alone is one call; another file behind the same name
#: (a link re-pointed, a rebuild) has another key and is resolved again
_RESOLVED: dict[tuple[str, int, int, int, int], str] = {}


def _resolved(path: Path) -> tuple[str, os.stat_result]:
    """The resolved path of ``path`` and the stat of the file it leads to (now)."""
    st = os.stat(path)
    key = (str(path), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)
    here = _RESOLVED.get(key)
    if here is None:
        if len(_RESOLVED) > 1024:
            _RESOLVED.clear()
        here = _RESOLVED[key] = str(path.resolve())
    return here, st


def check_fmus(system: Any, run: PlannedRun) -> None:
    """Refuse to run with other FMU files than the planned ones.

    The planner hashed the files the run loads into its id and its provenance; a worker
    that resolves other files (another ``$TAYLOR_NPC_FMU_DIR`` or working folder on a
    Dask worker) or finds them changed since (rebuilt while the study ran) would
    archive results under FMUs that did not produce them.

    Raises
    ------
    RunFailure
        Naming the instance and both files, or the file that changed.
    """
    actual = run_fmus(system, run.parameters)
    if sorted(actual) != sorted(run.fmus):
        raise RunFailure(f"this run loads the FMUs of {sorted(actual) or 'no instance'}, "
                         f"planned with {sorted(run.fmus) or 'none'}")
    for name, path in actual.items():
        planned = run.fmus[name]
        here, st = _resolved(path)
        if here != planned.path:
            raise RunFailure(f"{name}: this process loads {here}, the study was planned with "
                             f"{planned.path} (every worker needs the runner's FMU paths)")
        if (st.st_size, st.st_mtime_ns) != (planned.size, planned.mtime_ns):
            raise RunFailure(f"{name}: {here} changed after the study was planned (rebuilt "
                             "while it ran?); run the study again to plan with the new file")


@functools.lru_cache(maxsize=1)
def machine_provenance() -> dict[str, str]:
    """:func:`taylor_npc.archive.runs.machine_provenance` of this process, looked up once:
    the installed packages do not change under a running worker, and the lookup costs
    tens of milliseconds."""
    return archive.machine_provenance()


def _first_nonfinite(result: RunResult) -> str | None:
    if not result.signals:
        return None
    # one test over every value first: a finite run (nearly all) needs no signal by signal
    if np.isfinite(np.concatenate([a.ravel() for a in result.signals.values()])).all():
        return None
    for name, a in result.signals.items():
        bad = ~np.isfinite(a)
        if bad.any():
            i = int(np.argmax(bad.reshape(a.shape[0], -1).any(axis=1)))
            return f"diverged: {name} is {a.reshape(a.shape[0], -1)[i].tolist()} at t = {result.t[i]:g} s"
    return None


_PLAIN = frozenset((str, int, float))


def _plain(d: Mapping[str, Any]) -> bool:
    """True for a flat mapping of str to str, int or finite float: JSON holds it as it
    is, and :func:`~taylor_npc.common.records.jsonable` would change nothing. (The
    types are collected by C-level maps: a run's sixty parameters are all floats.)"""
    kinds = set(map(type, d.values()))
    if not kinds <= _PLAIN or not set(map(type, d)) <= {str}:
        return False
    if float not in kinds:
        return True
    if len(kinds) == 1:
        return all(map(math.isfinite, d.values()))
    return all(math.isfinite(v) for v in d.values() if type(v) is float)


def _canonical(d: Mapping[str, Any]) -> str:
    """:func:`~taylor_npc.common.records.canonical_json` of a mapping, the same text: a
    flat one of plain values (a run's parameters, metrics and timings) by the C encoder
    alone, without first copying it through ``jsonable`` (sixty parameters a run)."""
    if _plain(d):
        return json.dumps(d, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return canonical_json(d)


class _FloatsText:
    """:func:`_canonical` of mappings of str to finite float with the keys of the one
    before (a study's runs: sixty parameters, two or three of which change from run to
    run): the text of each ``"key":value`` kept, and made again only for a value that
    differs from the last one's. ``json.dumps`` sorted and formatted all sixty each run
    (60 us, 3 % of a short run). The text is the one ``json.dumps(d, sort_keys=True,
    separators=(",", ":"))`` writes: keys in sorted order, each as it quotes it, each
    finite float by ``float.__repr__`` (both its encoders use it); None (for
    :func:`_canonical` to write) for anything else.
    """

    def __init__(self) -> None:
        self.keys: tuple | None = None

    def __call__(self, d: Mapping[str, Any]) -> str | None:
        keys = tuple(d)
        if keys != self.keys:
            if not all(type(k) is str for k in keys):
                return None
            self.keys = keys
            self.order = sorted(range(len(keys)), key=keys.__getitem__)
            self.heads = [json.dumps(keys[i]) + ":" for i in self.order]
            self.last: list[Any] = [None] * len(keys)
            self.frags: list[str] = [""] * len(keys)
        values = list(d.values())
        last, frags, heads = self.last, self.frags, self.heads
        for j, i in enumerate(self.order):
            v = values[i]
            if type(v) is not float:
                return None
            w = last[j]
            # equal, and the same sign for zeros (-0.0 == 0.0, written apart)
            if v == w and (v or math.copysign(1.0, v) == math.copysign(1.0, w)):
                continue
            if not math.isfinite(v):
                return None
            last[j], frags[j] = v, heads[j] + repr(v)
        return "{" + ",".join(frags) + "}"


_PARAMETERS_TEXT = _FloatsText()


def _parameters_text(parameters: Mapping[str, Any]) -> str:
    """:func:`_canonical` of a run's complete parameters (:class:`_FloatsText`)."""
    text = _PARAMETERS_TEXT(parameters)
    return text if text is not None else _canonical(parameters)


#: (the study's metric definitions, their canonical JSON): one object for all the runs
#: of a study in a worker (its shared part, :func:`~.local_executor.split_task`)
_SPECS: tuple[Any, str] | None = None


def _metric_specs(specs: Mapping[str, Any]) -> str:
    global _SPECS
    last = _SPECS
    if last is None or last[0] is not specs:
        last = _SPECS = (specs, canonical_json(specs))
    return last[1]


def _info(info: Mapping[str, Any]) -> str:
    """The ``info`` record of a run: JSON with sorted keys, anything else as text."""
    if _plain(info):
        return json.dumps(info, sort_keys=True)
    return json.dumps(jsonable(info), sort_keys=True, default=str)


def failed_metrics(specs: Mapping[str, Any]) -> dict[str, float]:
    """Metrics of a failed run: NaN, and 0 for every met_limits flag.

    A failed run's partial signals are archived, but metrics over them would make a
    run that diverged at t = 0.5 s look like a good one in a sweep.
    """
    return {k: (0.0 if s["type"] == "met_limits" else math.nan) for k, s in specs.items()}


def execute_run(task: RunTask, notify: Callable[[Outcome], None] | None = None
                ) -> dict[str, Any]:
    """Run one case and archive it: the function every executor calls.

    Parameters
    ----------
    task : RunTask
    notify : callable, optional
        Called with the outcome as it stands once the result and its metrics are known,
        before the file is written (without ``write_s``, ``total_s``): an optimiser can
        tell the trial and draw the next while the file is written (writing a 3 s run's
        file is half of its time). What the file then holds is the same outcome; if the
        write fails the call returned or raised says so.

    Returns
    -------
    dict
        The outcome: id, status, error, metrics, timings, file.

    Notes
    -----
    A failure of the simulation or of a metric is recorded (status ``failed``, with its
    reason) in the run's file; only a failure to write the file or to unpack an FMU
    into the extraction cache propagates.
    """
    run = task.run
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    status, error, result = "ok", "", None
    try:
        system = _system_for(task.system_spec, task.base_dir)
        check_fmus(system, run)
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
    except ExtractionError:
        raise  # a full or read-only $TMPDIR: a storage fault, not this run's result
    except Exception as exc:  # any error of the simulation is this run's result
        status, error = "failed", f"{type(exc).__name__}: {exc}"
        tb = traceback.extract_tb(exc.__traceback__)
        if tb:
            error += f" ({Path(tb[-1].filename).name}:{tb[-1].lineno})"
    t2 = time.perf_counter()
    metrics = failed_metrics(task.metrics)
    if status == "ok":
        try:
            metrics = compute_metrics(task.metrics, result)
        except Exception as exc:
            status, error = "failed", f"metric: {type(exc).__name__}: {exc}"
    timings["metrics_s"] = time.perf_counter() - t2
    # The run's wall time to its result, kept in its file: the time spent writing the
    # file cannot be recorded in it (write_s and total_s go to the index only).
    timings["run_s"] = time.perf_counter() - t0
    if notify is not None:
        notify({"id": run.id, "status": status, "error": error, "metrics": dict(metrics),
                "timings": dict(timings), "file": os.path.basename(task.out_path)})
    record = {
        "id": run.id,
        "status": status,
        "error": error,
        "seed": str(run.seed),
        "parameters": _parameters_text(run.parameters),
        "labels": _canonical(run.labels),
        "metrics": _canonical(metrics),
        "metric_specs": _metric_specs(task.metrics),
        "timings": _canonical(timings),
        "info": _info(result.info if result is not None else {}),
        "host": os.uname().nodename,
        "pid": str(os.getpid()),
        # The process that started this one: the runner for a local worker, the Dask
        # worker for a run on a cluster (each executes in a child, see
        # execute_run_limited).
        "parent_pid": str(os.getppid()),
    }
    write_s = archive.write_run(
        task.out_path, result,
        {"study": task.study_record, "run": record,
         "provenance": {**task.provenance, **machine_provenance()}},
        task.attachments,
    )
    timings["write_s"] = write_s
    timings["total_s"] = time.perf_counter() - t0
    return {"id": run.id, "status": status, "error": error, "metrics": metrics,
            "timings": timings, "file": os.path.basename(task.out_path)}


def record_died(task: RunTask, reason: str) -> Outcome:
    """Record a run whose worker died: a file with status failed and no signals."""
    record = {"id": task.run.id, "status": "failed", "error": reason,
              "seed": str(task.run.seed), "parameters": canonical_json(task.run.parameters),
              "labels": canonical_json(task.run.labels),
              "metrics": canonical_json(failed_metrics(task.metrics)),
              "metric_specs": canonical_json(task.metrics),
              "timings": "{}", "info": "{}"}
    provenance = {**task.provenance, **machine_provenance()}
    archive.write_run(task.out_path, None, {"study": task.study_record, "run": record,
                                            "provenance": provenance}, task.attachments)
    return {"id": task.run.id, "status": "failed", "error": reason,
            "metrics": archive.decode_run_record(record)["metrics"], "timings": {},
            "file": Path(task.out_path).name}



"""The local executor: a study's runs on worker processes of this machine.

The pool itself (:mod:`taylor_npc.studies.workers`) knows nothing of studies; this
module gives it :func:`~taylor_npc.studies.execute.execute_run`, the per-worker set-up
and the record of a run whose worker died.
"""

from __future__ import annotations

from collections import deque
from multiprocessing import get_context
from typing import Any, Iterator

from .execute import Outcome, RunTask, execute_run, prime_seeded, record_died
from .plan import PlannedRun
from .workers import WorkerPool

__all__ = ["run_local", "started_pool", "LocalPool", "one_blas_thread", "split_task", "join_task"]


def run_local(tasks: list[RunTask], workers: int, timeout: float,
               lock_fd: int) -> Iterator[Outcome | None]:
    """Local worker processes (:class:`~taylor_npc.studies.workers.WorkerPool`).

    A worker that dies (segfault in an FMU, os._exit, out of memory) takes only the run
    it was executing with it, which is recorded failed; so does a run past ``timeout``.
    """
    pool = WorkerPool(mp_context(), workers, execute_run, one_blas_thread, record_died,
                      timeout=timeout, close_fds=(lock_fd,), split=split_task,
                      join=join_task)
    try:
        yield from pool.run(tasks)
    finally:
        pool.close()


def started_pool(workers: int, timeout: float) -> WorkerPool:
    """:func:`run_local`'s pool, its workers forked now, before the runs are planned:
    each loads and instantiates the FMUs of the system seeded last
    (:func:`~taylor_npc.studies.execute.seed_system`,
    :func:`~taylor_npc.studies.execute.prime_seeded`) while the runner plans, writes
    the index and makes the tasks (a worker's first short run took 45-65 ms, 2-3 ms
    the next); the answers of short runs are gathered (``gather``). Forked before the
    runner takes the output folder's lock, they do not hold it; a worker forked later
    to replace one is told to close it (``close_fds``). The caller runs the tasks with
    ``run`` and ends the pool with ``close``.
    """
    pool = WorkerPool(mp_context(), workers, execute_run, one_blas_thread, record_died,
                      timeout=timeout, split=split_task, join=join_task, prime=prime_seeded,
                      gather=True)
    pool.start()
    return pool


_SHARED = ("system_spec", "metrics", "study_record", "attachments", "provenance")


def split_task(task: RunTask) -> tuple[tuple, tuple]:
    """The parts of a task that the study's other tasks share (the same objects, made
    once by the runner: the system, the metrics, the study record, the attachments, the
    provenance and the FMU files of the runs that load the same FMUs), and the rest, as
    a tuple of plain values. The pool sends each part to a worker once instead of with
    every run (46 KB of attachments per short run, pickled on both sides), and the rest
    pickles without the dataclasses' reconstruction (half the bytes and time)."""
    run = task.run
    return ((*(getattr(task, k) for k in _SHARED), run.fmus),
            (run.id, run.parameters, run.study_set, run.labels, run.seed, task.base_dir,
             task.out_path))


def join_task(rest: tuple, parts: tuple) -> RunTask:
    """:func:`split_task` undone, in the worker."""
    run_id, parameters, study_set, labels, seed, base_dir, out_path = rest
    system_spec, metrics, study_record, attachments, provenance, fmus = parts
    return RunTask(PlannedRun(run_id, parameters, study_set, labels, seed, fmus), system_spec,
                   base_dir, metrics, out_path, study_record, provenance, attachments)


class LocalPool:
    """Local worker processes kept across several calls of :meth:`run` (the batches of
    an optimisation), each call like :func:`run_local`; :meth:`close` ends them.

    Each run's outcome is announced ``early`` too, once its metrics are known and before
    its file is written (:func:`~taylor_npc.studies.execute.execute_run`'s ``notify``);
    ``tasks`` given as a deque is a queue the caller may add to while the call goes on
    (:meth:`~taylor_npc.studies.workers.WorkerPool.run`)."""

    def __init__(self, workers: int, timeout: float, lock_fd: int) -> None:
        self._pool = WorkerPool(mp_context(), workers, execute_run, one_blas_thread,
                                record_died, timeout=timeout, close_fds=(lock_fd,), keep=True,
                                split=split_task, join=join_task, early=True)

    def run(self, tasks: list[RunTask] | deque) -> Iterator[Outcome | None]:
        yield from self._pool.run(tasks)

    def close(self) -> None:
        self._pool.close()


_BLAS_LIMIT: Any = None


def one_blas_thread() -> None:
    """Worker initializer: one BLAS thread per worker process.

    The runs multiply 8 x 8 matrices at most; with OpenBLAS's default of one thread
    per core, N workers on N cores oversubscribe the machine and a co-simulated run
    took 1.7 times as long with two workers as alone (benchmarks/study_throughput.py:
    speed-up 1.19x, 1.87x with this limit). Dask's nanny sets the same limit for its
    workers through the environment; so does ``taylor-npc run`` for its own process
    (:mod:`taylor_npc.common.blas_threads`), whose forked workers then have nothing to
    set.
    """
    global _BLAS_LIMIT
    from ..common.blas_threads import started_with_one

    if started_with_one():  # forked from a runner whose libraries loaded with one thread
        return
    from threadpoolctl import threadpool_limits

    _BLAS_LIMIT = threadpool_limits(limits=1)


def mp_context() -> Any:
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



"""The Dask executor: a study's runs on a Dask distributed cluster.

Each run executes in a fresh child process of its Dask worker
(:func:`execute_run_limited`), so that a run past its time limit can be killed without
taking the worker with it. ``python -m taylor_npc.studies.dask_executor --worker`` is
that child.
"""

from __future__ import annotations

import os
import sys
from typing import Any, Iterator

from .errors import ExecutorError
from .execute import Outcome, RunTask, execute_run, machine_provenance, record_died
from .local_executor import one_blas_thread
from .workers import StorageFault, set_parent_death_signal

__all__ = ["connect_dask", "run_dask", "execute_run_limited"]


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
    proc = subprocess.Popen([sys.executable, "-m", "taylor_npc.studies.dask_executor", "--worker"],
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
            return record_died(task, f"timed out after {timeout:g} s "
                               "(executor.run_timeout, --run-timeout)")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    if ready != b"ready\n" or proc.returncode != 0 or not out:
        tail = err.decode(errors="replace").strip().splitlines()[-1:] or [""]
        return record_died(task, f"worker process died while running this case "
                           f"(exit code {proc.returncode}) {tail[0]}".strip())
    kind, body = pickle.loads(out)
    if kind == "storage":
        raise StorageFault(body)
    return body if kind == "ok" else record_died(task, f"runner error: {body}")


def _worker_subprocess() -> int:
    """``python -m taylor_npc.studies.dask_executor --worker``: one pickled task, stdin -> stdout."""
    import pickle

    set_parent_death_signal()
    task = pickle.loads(sys.stdin.buffer.read())
    one_blas_thread()
    machine_provenance()  # this machine's package versions, looked up before the clock starts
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


def run_dask(tasks: list[RunTask], client: Any, timeout: float) -> Iterator[Outcome]:
    """The runs on the cluster of ``client``, yielded as they finish.

    A worker that dies takes only its run, recorded failed (``KilledWorker``); a storage
    fault of a worker stops the study.
    """
    from distributed import as_completed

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
                continue
            exc = fut.exception()
            if isinstance(exc, StorageFault):
                raise exc
            if type(exc).__name__ == "KilledWorker":
                yield record_died(t, "Dask worker died while running this case (KilledWorker)")
            else:
                yield record_died(t, f"runner error: {type(exc).__name__}: {exc}")
    finally:
        client.cancel(futures)


if __name__ == "__main__" and sys.argv[1:] == ["--worker"]:
    sys.exit(_worker_subprocess())

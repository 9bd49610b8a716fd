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

__all__ = ["connect_dask", "parse_scheduler_address", "run_dask", "execute_run_limited", "SCHEMES"]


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
    # A Client whose connection failed closes itself when collected, and that close
    # times out too: Python prints it as "Exception ignored in Client.__del__" with a
    # traceback after the one line that already said the scheduler does not answer.
    previous = sys.unraisablehook
    if getattr(previous, "_taylor_npc", False):
        return

    def hook(unraisable: Any) -> None:
        if getattr(unraisable.object, "__qualname__", "") != "Client.__del__":
            previous(unraisable)

    hook._taylor_npc = True  # type: ignore[attr-defined]
    sys.unraisablehook = hook


#: Address schemes a scheduler may be reached by from another process (``inproc://``
#: exists only inside one process; ``ucx://`` needs the separate ``distributed-ucxx``).
SCHEMES = ("tcp", "tls", "ws", "wss")


def _schemes() -> tuple[str, ...]:
    import importlib.util

    return SCHEMES + (("ucx",) if importlib.util.find_spec("distributed_ucxx") else ())


def parse_scheduler_address(address: str) -> tuple[str, str, int]:
    """``SCHEME://HOST:PORT`` (the scheme defaults to tcp) as its three parts.

    Checked without contacting anything, so a malformed address is refused at once.

    Raises
    ------
    ValueError
        With one line saying what is wrong and what is expected.
    """
    import re

    expected = f"expected SCHEME://HOST:PORT with SCHEME one of {', '.join(_schemes())}"
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    if scheme not in _schemes():
        why = (" (ucx needs the package distributed-ucxx)" if scheme == "ucx" else
               " (an inproc address exists only inside one process)" if scheme == "inproc"
               else "")
        raise ValueError(f"unsupported scheme {scheme!r}{why}; {expected}")
    m = re.fullmatch(r"(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+):([0-9]{1,5})", rest)
    if m is None:
        raise ValueError(f"{rest!r} is not HOST:PORT; {expected}")
    host, port = m.group(1).strip("[]"), int(m.group(2))
    if not 1 <= port <= 65535:
        raise ValueError(f"port {port} is outside 1..65535")
    return scheme, host, port


def connect_dask(scheduler: str, timeout_s: float = 5.0) -> Any:
    """A Dask client, or :class:`ExecutorError` with one line.

    A malformed address (:func:`parse_scheduler_address`), a host that does not resolve
    and a port where nothing listens are refused at once; a scheduler that accepts the
    connection but does not answer, after ``timeout_s``.
    """
    import socket

    try:
        scheme, host, port = parse_scheduler_address(scheduler)
    except ValueError as exc:
        raise ExecutorError(f"Dask scheduler address {scheduler!r}: {exc}") from None
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass  # distributed would retry a refused connection for the whole timeout
    except OSError as exc:
        why = exc.strerror or str(exc) or type(exc).__name__
        raise ExecutorError(f"cannot reach the Dask scheduler at {scheduler}: {why}") from None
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

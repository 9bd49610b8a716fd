"""Local worker processes of a study: one run at a time each, killed with their runner.

Why not :class:`concurrent.futures.ProcessPoolExecutor`: it cannot say which run a
worker is executing, so it can neither kill one run that exceeds its time limit nor
tell which run killed a worker; its workers outlive a runner killed with ``kill -9``
(and hold its lock), and its queue threads print "Exception ignored" at exit after a
worker died. Here each worker is a process with a pipe of its own:

- the runner sends a task, the worker answers with one message per task, in order, so
  the runner knows what every worker is doing and since when; a worker holds at most
  one task more than the one it runs (:data:`DEPTH`), so it starts the next run the
  moment it answered, without waiting for the runner to wake up and send it (on a
  short run that round trip was a third of the wall time); with ``gather``, short runs
  are queued deeper and the runner wakes for several answers at once, about every
  :data:`GATHER_EVERY_S` (:func:`gathered`);
- the parts a study's tasks share (``shared``: its system, metrics, attachments) are
  sent to each worker once, then referred to by a token (``split``, ``join``):
  a short run's task pickled 46 KB of attachments, per run, on both sides of the pipe;
- a worker asks the kernel for SIGKILL when its parent dies (``PR_SET_PDEATHSIG``,
  Linux), and exits when the pipe to the runner reads end-of-file (any POSIX system);
- a worker ignores SIGINT, SIGTERM and SIGHUP: the runner, which gets them too when a
  terminal or a batch system signals the process group, stops its workers itself and
  keeps their runs pending, so an interruption is never recorded as a run's failure;
- a run past its wall-clock limit is stopped by killing its worker (a hung FMU cannot
  be interrupted any other way) and recorded failed; a new worker takes its place;
- a worker is forked with the runner's objects frozen (:func:`gc.freeze`), and freezes
  what its first run left: its collections walk only what each run makes, and never
  write to the pages it shares with the runner (two workers' collections walking
  their inherited heaps cost each 16 % more CPU per short run than one alone);
- workers can be started before their tasks exist (:meth:`WorkerPool.start`): each
  runs ``prime`` (the study's FMUs loaded and instantiated) while the runner plans,
  and says ``ready`` when done; a worker that dies before it said so had started none
  of the tasks it was given, which go back to the queue, and its place is taken by a
  worker that does not prime.
"""

from __future__ import annotations

import ctypes
import gc
import math
import os
import pickle
import select
import signal
import time
from collections import deque
from typing import Any, Callable, Iterator

from ..common.collector import frozen_heap

__all__ = ["StorageFault", "WorkerPool", "set_parent_death_signal"]

_PR_SET_PDEATHSIG = 1

#: Tasks a worker holds at once: the one it runs and the next.
DEPTH = 2

#: With ``gather``, runs shorter than this (the shortest of the last eight, as their
#: workers timed them) are gathered: each worker holds :func:`gathered` runs beyond the
#: one it runs and the next, and the runner, once every worker has them, waits about
#: that many runs before it looks at the pipes again, then reads every answer waiting.
#: Each wake-up took a core from a worker, and cost the runner as much as the answers it
#: read (two workers on two cores were preempted 1150 times in 1000 runs of 2 ms, 740
#: times with one run gathered; the runner's CPU per answer halved from one to four).
GATHER_BELOW_S = 0.010

#: With ``gather``, the runner wakes about this often, for :data:`GATHER_MOST` runs per
#: worker at most.
GATHER_EVERY_S = 0.008
GATHER_MOST = 8


def gathered(run_s: float) -> int:
    """The runs gathered beyond :data:`DEPTH` per worker, for runs of ``run_s``: as many as
    take about :data:`GATHER_EVERY_S` (at least 1, at most :data:`GATHER_MOST`); 0 for runs
    of :data:`GATHER_BELOW_S` or more."""
    if run_s >= GATHER_BELOW_S:
        return 0
    return max(1, min(GATHER_MOST, int(GATHER_EVERY_S / max(run_s, 1e-9))))


def _dumps(obj: Any) -> bytes:
    """A message as the pipe carries it. Plain pickle: Connection.send's ForkingPickler
    (a new pickler and buffer per message, for the reducers of sockets and connections,
    which no task or answer holds) cost more than the message itself."""
    return pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)


_loads = pickle.loads


class StorageFault(Exception):
    """Writing a run's file failed (disk full, read-only, permissions): not a run result."""


def set_parent_death_signal(sig: int = signal.SIGKILL) -> bool:
    """Ask the kernel to send ``sig`` to this process when its parent exits (Linux).

    Returns
    -------
    bool
        False where ``prctl`` is not available (then only the pipe ends a worker).
    """
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _storage_message(exc: OSError, fallback: str) -> str:
    where = exc.filename or fallback
    return f"{where}: {exc.strerror or exc}"


def _read_task(msg: Any, shared: dict[int, Any], join: Callable[[Any, tuple], Any] | None
               ) -> Any:
    """The task of one message ``(reset, new shared objects, their tokens, the rest)``;
    None to stop."""
    if msg is None:
        return None
    reset, new, tokens, rest = msg
    if reset:
        shared.clear()
    shared.update(new)
    return join(rest, tuple(shared[t] for t in tokens)) if join is not None else rest


def worker_main(conn: Any, parent_pid: int, close_fds: tuple[int, ...],
                execute: Callable[..., dict[str, Any]], init: Callable[[], None],
                join: Callable[[Any, tuple], Any] | None = None, early: bool = False,
                prime: Callable[[], None] | None = None) -> None:
    """Body of a worker process: run the tasks the pipe brings until it closes.

    With ``early``, ``execute(task, notify)``: what it passes to ``notify`` goes to the
    runner at once as an ``early`` message, ahead of the task's answer. With ``prime``,
    that is called first (whatever it raises is left to the runs to meet) and a
    ``ready`` message then goes ahead of every answer."""
    set_parent_death_signal(signal.SIGKILL)
    if os.getppid() != parent_pid:  # the runner died before the line above took effect
        os._exit(0)
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)
    for fd in close_fds:  # the runner's lock, inherited through fork
        try:
            os.close(fd)
        except OSError:
            pass
    init()
    if prime is not None:
        try:
            prime()
        except BaseException:  # noqa: BLE001 - the runs meet it again and say what it is
            pass
        try:
            conn.send_bytes(_dumps(("ready", None)))
        except (OSError, EOFError):
            os._exit(0)
    shared: dict[int, Any] = {}

    def notify(body: Any) -> None:
        conn.send_bytes(_dumps(("early", body)))

    first_done = False
    while True:
        try:
            task = _read_task(_loads(conn.recv_bytes()), shared, join)
        except (EOFError, OSError):
            os._exit(0)
        if task is None:
            os._exit(0)
        t0 = time.perf_counter()
        try:
            msg: tuple = ("ok", execute(task, notify) if early else execute(task))
        except OSError as exc:
            msg = ("storage", _storage_message(exc, getattr(task, "out_path", "?")))
        except BaseException as exc:  # noqa: BLE001 - reported to the runner as this run's
            msg = ("error", f"{type(exc).__name__}: {exc}")
        msg += (time.perf_counter() - t0,)  # how long it took here
        try:
            conn.send_bytes(_dumps(msg))
        except (OSError, EOFError):
            os._exit(0)
        if not first_done:
            # what the first run left (the system, its FMU instances, the caches), with
            # the runner's objects, out of this worker's collections from now on (at
            # most the first run's garbage is kept with it, until the worker ends)
            first_done = True
            gc.freeze()


class _Worker:
    def __init__(self, ctx: Any, close_fds: tuple[int, ...], execute: Callable, init: Callable,
                 join: Callable | None = None, early: bool = False,
                 prime: Callable | None = None):
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=worker_main, daemon=True,
                                args=(child, os.getpid(), close_fds, execute, init, join, early,
                                      prime))
        self.proc.start()
        child.close()
        # a priming worker has started no task until it said ready (the tasks it is
        # given meanwhile wait in its pipe)
        self.ready = prime is None
        self.tasks: deque = deque()  # given, not answered; the first is running
        self.since = 0.0  # when the first started (as far as the runner can tell)
        self.sent: set[int] = set()  # tokens of the shared objects this worker holds
        self.generation = -1  # of the pool's tokens when ``sent`` was filled
        # Connection.poll() builds a selector per call (multiprocessing's wait()): a
        # poll object of its own, made once, tells whether the pipe has more to read
        self._pipe = select.poll()
        self._pipe.register(self.conn.fileno(), select.POLLIN)

    def readable(self) -> bool:
        """An answer (or the end of the pipe) is waiting to be read."""
        return bool(self._pipe.poll(0))

    @property
    def task(self) -> Any:
        """The task it runs, or None."""
        return self.tasks[0] if self.tasks else None

    def give(self, task: Any, rest: Any, parts: tuple, tokens: dict[int, int],
             generation: int) -> None:
        """Send ``task`` as ``rest`` and the tokens of its shared ``parts`` (those this
        worker does not hold yet with it)."""
        reset = generation != self.generation
        if reset:
            self.sent, self.generation = set(), generation
        new, mine = {}, []
        for obj in parts:
            token = tokens[id(obj)]
            mine.append(token)
            if token not in self.sent:
                new[token] = obj
                self.sent.add(token)
        self.conn.send_bytes(_dumps((reset, new, tuple(mine), rest)))
        if not self.tasks:
            self.since = time.monotonic()
        self.tasks.append(task)

    def answered(self) -> Any:
        """The first task is answered: the next, if any, runs from now."""
        task = self.tasks.popleft()
        self.since = time.monotonic()
        return task

    def kill(self) -> None:
        _kill_all([self])


def _kill_all(workers: list[_Worker], wait: bool = True) -> None:
    """Kill the workers, then (``wait``) wait for each: they end at the same time, not
    one after the other (about 6 ms each)."""
    for w in workers:
        if w.proc.is_alive():
            w.proc.kill()
    if wait:
        _reap(workers)


def _reap(workers: list[_Worker]) -> None:
    for w in workers:
        w.proc.join()
        w.conn.close()


class WorkerPool:
    """N single-run worker processes (see the module docstring).

    Parameters
    ----------
    ctx : multiprocessing context
    workers : int
    execute : callable
        ``execute(task) -> outcome``, picklable (module level).
    init : callable
        Run once in each worker before its first task.
    on_died : callable
        ``on_died(task, reason) -> outcome`` in the runner, for a run that killed its
        worker or exceeded the limit.
    timeout : float
        Wall-clock seconds per run; 0 for no limit.
    close_fds : tuple of int
        File descriptors a forked worker must not keep (the runner's lock).
    keep : bool
        Keep the workers alive after a call of :meth:`run` that ended normally, for the
        next call (an optimisation runs its trials batch by batch, and a worker's first
        co-simulated run costs seconds more than the next); :meth:`close` ends them.
    split : callable, optional
        ``split(task) -> (parts, rest)``: the objects the task refers to that other
        tasks of the same call of :meth:`run` refer to as well (the same objects, by
        identity), and the task without them; each part is sent to a worker once per
        call, ``rest`` with every task.
    join : callable, optional
        ``join(rest, parts) -> task`` in the worker (module level, picklable); given
        with ``split``.
    early : bool
        ``execute(task, notify)``: each worker sends what ``execute`` passes to
        ``notify`` at once, and :meth:`run` yields it as ``{**body, "early": True}``
        before the task's outcome (which follows, as for every task).
    prime : callable, optional
        Run in each worker that :meth:`start` forks, after ``init``, before its first
        task (module level, picklable): what every task needs first, made while the
        caller still prepares the tasks. Not run in a worker that replaces one.
    gather : bool
        Gather the answers of short tasks (:data:`GATHER_BELOW_S`): a runner whose
        every answer is acted on at once (an optimiser's early outcomes) leaves it off.
    """

    def __init__(self, ctx: Any, workers: int, execute: Callable, init: Callable,
                 on_died: Callable[[Any, str], dict[str, Any]], timeout: float = 0.0,
                 close_fds: tuple[int, ...] = (), keep: bool = False,
                 split: Callable[[Any], tuple[tuple, Any]] | None = None,
                 join: Callable[[Any, tuple], Any] | None = None, early: bool = False,
                 prime: Callable[[], None] | None = None, gather: bool = False) -> None:
        if (split is None) != (join is None):
            raise ValueError("split and join go together")
        self.ctx, self.n, self.execute, self.init = ctx, workers, execute, init
        self.on_died, self.timeout, self.close_fds = on_died, float(timeout), close_fds
        self.keep, self.split, self.join, self.early = keep, split, join, early
        self.prime, self.gather = prime, gather
        self._idle: list[_Worker] = []
        self._killed: list[_Worker] = []  # killed as a call ended, not yet waited for
        self._generation = 0

    def close(self) -> None:
        """End the workers kept by ``keep`` or started by :meth:`start` and not used, and
        wait for those a call of :meth:`run` killed as it ended."""
        _kill_all(self._idle)
        _reap(self._killed)
        self._idle, self._killed = [], []

    def start(self, n: int | None = None) -> None:
        """Fork ``n`` workers (default the pool's number) now, before the first call of
        :meth:`run`, which takes them: each runs ``prime`` while the caller prepares the
        tasks. Those :meth:`run` does not need wait for :meth:`close`."""
        n = self.n if n is None else n
        self._idle += [self._new(prime=True) for _ in range(n - len(self._idle))]

    def _new(self, prime: bool = False) -> _Worker:
        # forked with the runner's objects frozen: the worker's collections never walk
        # them (nor write to the pages it shares with the runner)
        with frozen_heap():
            return _Worker(self.ctx, self.close_fds, self.execute, self.init, self.join,
                           self.early, self.prime if prime else None)

    def run(self, tasks: list[Any] | deque, heartbeat_s: float = 2.0
            ) -> Iterator[dict[str, Any] | None]:
        """Yield the outcome of every task, and None every ``heartbeat_s`` while waiting
        and once as soon as the first tasks are handed to the workers (the caller may
        start work of its own then without holding the hand-over back).

        ``tasks`` given as a :class:`collections.deque` is the queue itself: tasks the
        caller appends to it between two outcomes run in this call too (an optimiser
        adds the trials it drew while the first ran: a worker that finishes one starts
        the next without waiting for the others). The call ends when the queue is empty
        and no task is in flight; its workers are those of its first tasks.

        Raises
        ------
        StorageFault
            A worker could not write a run's file; the other runs in flight are stopped
            (their workers killed) and stay unfinished.
        """
        pending = tasks if isinstance(tasks, deque) else deque(tasks)
        recent: deque = deque(maxlen=8)  # the last runs' times, as their workers took them
        want = min(self.n, len(pending))
        pool, self._idle = self._idle[:want], self._idle[want:]
        pool += [self._new() for _ in range(want - len(pool))]
        # The shared objects of this call, by identity; ``keep_alive`` holds them so
        # that no id is reused while the tokens stand.
        self._generation += 1
        tokens: dict[int, int] = {}
        keep_alive: list[Any] = []

        def give(w: _Worker) -> None:
            task = pending.popleft()
            parts, rest = self.split(task) if self.split is not None else ((), task)
            for obj in parts:
                if id(obj) not in tokens:
                    tokens[id(obj)] = len(keep_alive)
                    keep_alive.append(obj)
            w.give(task, rest, parts, tokens, self._generation)

        # One poll object for the whole call, each worker's pipe and process sentinel
        # registered once: multiprocessing's wait() builds a selector and registers
        # every descriptor again on each call, once per answer of a short run.
        poller = select.poll()
        where: dict[int, int] = {}  # descriptor -> index of its worker in ``pool``
        watched: dict[int, tuple[int, int]] = {}  # index -> its two descriptors

        def watch(i: int) -> None:
            watched[i] = (pool[i].conn.fileno(), pool[i].proc.sentinel)
            for fd in watched[i]:
                poller.register(fd, select.POLLIN)
                where[fd] = i

        def requeue(i: int) -> None:
            """Worker ``i`` is lost before it said ready: none of its tasks started; they
            go back to the front of the queue, for the worker that takes its place."""
            pending.extendleft(reversed(list(pool[i].tasks)))
            pool[i].tasks.clear()
            replace(i)

        def replace(i: int) -> None:
            """A new worker in place of worker ``i`` (killed here if alive)."""
            for fd in watched.pop(i):  # before its descriptors close and are reused
                poller.unregister(fd)
                del where[fd]
            pool[i].kill()
            pool[i] = self._new()
            watch(i)

        for i in range(len(pool)):
            watch(i)
        ended = False
        handed = False
        try:
            while pending or any(w.tasks for w in pool):
                for w in pool:
                    if not w.tasks and pending:
                        give(w)
                # more tasks each (the next, and with gather those of ``gathered``) while
                # there are more than enough for every worker (at the end of the study a
                # run queued behind a long one would wait while another worker idles)
                run_s = min(recent, default=1.0) if self.gather else 1.0
                extra = gathered(run_s)
                depth = DEPTH + extra
                for w in pool:
                    while len(w.tasks) < depth and len(pending) >= len(pool):
                        give(w)
                if not handed:
                    handed = True
                    yield None
                busy = [w for w in pool if w.tasks]
                now = time.monotonic()
                wait_s = heartbeat_s
                if self.timeout > 0:
                    wait_s = min(wait_s, max(0.0, min(w.since + self.timeout for w in busy) - now))
                if (extra and len(pending) >= len(pool)
                        and all(len(w.tasks) == depth for w in pool)):
                    # every worker has ``extra`` runs queued behind the next: wait about
                    # as many
                    time.sleep(min(extra * run_s, wait_s))
                events = poller.poll(math.ceil(wait_s * 1000))
                ready = {where[fd] for fd, _ in events}
                ended_fds = {fd for fd, _ in events if fd == watched[where[fd]][1]}
                progressed = False
                for i in range(len(pool)):
                    w = pool[i]
                    if w.task is None:
                        if i in ready:  # a worker without a task: its ready, or its end
                            progressed = True
                            msg = None
                            if w.readable() and watched[i][1] not in ended_fds:
                                try:
                                    msg = _loads(w.conn.recv_bytes())
                                except (EOFError, OSError):
                                    pass
                            if msg is not None and msg[0] == "ready":
                                w.ready = True
                            else:  # it ended without a task: nothing to record
                                replace(i)
                        continue
                    if i in ready:
                        # every answer waiting in the pipe (a worker holds two tasks)
                        while w.tasks:
                            task = w.task
                            if w.readable():
                                try:
                                    msg = _loads(w.conn.recv_bytes())
                                except (EOFError, OSError):
                                    msg = None
                            elif watched[i][1] not in ended_fds:
                                break  # nothing more from it yet (its process lives)
                            else:
                                msg = None
                            progressed = True
                            if msg is not None and msg[0] == "ready":
                                w.ready = True
                                w.since = time.monotonic()  # its first task starts now
                                continue
                            if msg is None and not w.ready:  # it died priming
                                requeue(i)
                                break
                            if msg is not None and msg[0] == "early":
                                yield {**msg[1], "early": True}
                                continue
                            if msg is None:  # the run killed its worker
                                w.kill()
                                code = w.proc.exitcode
                                how = (f"signal {signal.Signals(-code).name}" if code and code < 0
                                       else f"exit code {code}")
                                pending.extendleft(reversed(list(w.tasks)[1:]))  # never started
                                replace(i)
                                yield self.on_died(task, "worker process died while running "
                                                         f"this case ({how})")
                                break
                            w.answered()
                            kind, body = msg[0], msg[1]
                            recent.append(msg[2])
                            if kind == "storage":
                                raise StorageFault(body)
                            yield body if kind == "ok" else self.on_died(task, f"runner error: {body}")
                    elif self.timeout > 0 and time.monotonic() - w.since >= self.timeout:
                        if not w.ready:  # priming past the limit
                            requeue(i)
                            progressed = True
                            continue
                        task = w.task
                        pending.extendleft(reversed(list(w.tasks)[1:]))  # never started
                        replace(i)
                        yield self.on_died(task, f"timed out after {self.timeout:g} s "
                                                 "(executor.run_timeout, --run-timeout)")
                        progressed = True
                if not progressed:
                    yield None
            ended = True
        finally:
            if self.keep and ended:
                self._idle += pool
            else:
                # they end while the caller goes on (its last index); close() waits
                _kill_all(pool, wait=False)
                self._killed += pool

"""The local worker pool's protocol: shared parts sent once, a worker holding a
second task, a dead worker's queued task run again, workers started before their tasks
priming themselves (studies/workers.py)."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, replace
from multiprocessing import get_context

import pytest

from taylor_npc.studies.workers import (DEPTH, GATHER_BELOW_S, GATHER_EVERY_S, GATHER_MOST,
                                         WorkerPool, gathered)


@dataclass
class Task:
    name: str
    blob: bytes | None


def split(task: Task) -> tuple[tuple, Task]:
    return (task.blob,), replace(task, blob=None)


def join(rest: Task, parts: tuple) -> Task:
    return replace(rest, blob=parts[0])


_SEEN: list = []  # in the worker: every blob kept, so that no id is reused


def execute(task: Task) -> dict:
    if task.name == "die":
        os._exit(3)
    _SEEN.append(task.blob)
    # the id of the blob in the worker: one object per worker when sent once
    return {"name": task.name, "pid": os.getpid(), "blob_id": id(task.blob),
            "blob_len": len(task.blob)}


def init() -> None:
    pass


def died(task: Task, reason: str) -> dict:
    return {"name": task.name, "died": reason}


@pytest.mark.parametrize("method", ["fork", "spawn"])  # spawn: a runner with threads
def test_shared_parts_reach_each_worker_once_and_whole(method):
    blob = bytes(range(256)) * 200
    tasks = [Task(str(i), blob) for i in range(12)]
    pool = WorkerPool(get_context(method), 2, execute, init, died, split=split, join=join)
    out = [o for o in pool.run(tasks) if o is not None]
    assert sorted(o["name"] for o in out) == sorted(t.name for t in tasks)
    assert all(o["blob_len"] == len(blob) for o in out)
    by_pid: dict[int, set] = {}
    for o in out:
        by_pid.setdefault(o["pid"], set()).add(o["blob_id"])
    # pickled with every task, each run would see a fresh copy
    assert all(len(ids) == 1 for ids in by_pid.values()), by_pid


def test_a_dead_worker_takes_only_its_own_run_and_the_queued_one_runs():
    blob = b"x" * 1000
    # one worker: it holds "die" and the task after it when it dies
    tasks = [Task(n, blob) for n in ("a", "die", "b", "c", "d")]
    pool = WorkerPool(get_context("fork"), 1, execute, init, died, split=split, join=join)
    out = [o for o in pool.run(tasks) if o is not None]
    assert sorted(o["name"] for o in out) == ["a", "b", "c", "d", "die"]
    dead = [o for o in out if "died" in o]
    assert [o["name"] for o in dead] == ["die"]
    assert "exit code 3" in dead[0]["died"]
    assert len({o["pid"] for o in out if o["name"] in "bcd"}) == 1


# ------------------------------------------------------------- workers started early
_PRIMED: list = []  # in a worker: what its prime did


def prime_ok() -> None:
    _PRIMED.append(os.getpid())


def prime_dies() -> None:
    os._exit(5)


def prime_hangs() -> None:
    time.sleep(600)


def prime_raises() -> None:
    raise RuntimeError("no FMU here")


def execute_primed(task: Task) -> dict:
    return {"name": task.name, "pid": os.getpid(), "primed": list(_PRIMED)}


def test_started_workers_prime_before_their_first_task():
    pool = WorkerPool(get_context("fork"), 2, execute_primed, init, died, split=split,
                      join=join, prime=prime_ok)
    pool.start()
    try:
        out = [o for o in pool.run([Task(str(i), b"x") for i in range(8)]) if o is not None]
    finally:
        pool.close()
    assert sorted(o["name"] for o in out) == [str(i) for i in range(8)]
    assert len({o["pid"] for o in out}) == 2  # the two started workers ran them
    assert all(o["primed"] == [o["pid"]] for o in out)  # each primed once, itself


def test_a_prime_that_raises_leaves_the_worker_to_run_its_tasks():
    pool = WorkerPool(get_context("fork"), 1, execute_primed, init, died, split=split,
                      join=join, prime=prime_raises)
    pool.start()
    try:
        out = [o for o in pool.run([Task(n, b"x") for n in "abc"]) if o is not None]
    finally:
        pool.close()
    assert [o["name"] for o in out] == ["a", "b", "c"] and len({o["pid"] for o in out}) == 1


@pytest.mark.parametrize("prime, timeout", [(prime_dies, 0.0), (prime_hangs, 2.0)],
                         ids=["dies", "past-the-limit"])
def test_a_worker_lost_while_priming_had_started_none_of_its_tasks(prime, timeout):
    """Its tasks (given while it primed: they waited in its pipe) run on a worker that
    replaces it, which does not prime; none is recorded as killed or timed out."""
    pool = WorkerPool(get_context("fork"), 1, execute_primed, init, died, timeout=timeout,
                      split=split, join=join, prime=prime)
    pool.start()
    (first,) = pool._idle
    try:
        out = [o for o in pool.run([Task(n, b"x") for n in "abcd"]) if o is not None]
    finally:
        pool.close()
    assert [o["name"] for o in out] == ["a", "b", "c", "d"]
    assert not any("died" in o for o in out)
    assert all(o["primed"] == [] for o in out) and len({o["pid"] for o in out}) == 1
    assert out[0]["pid"] != first.proc.pid and not first.proc.is_alive()


def test_started_workers_a_call_does_not_need_end_with_close():
    pool = WorkerPool(get_context("fork"), 3, execute_primed, init, died, split=split,
                      join=join, prime=prime_ok)
    pool.start()
    procs = [w.proc for w in pool._idle]
    out = [o for o in pool.run([Task("only", b"x")]) if o is not None]
    assert [o["name"] for o in out] == ["only"]
    (used,) = [p for p in procs if p.pid == out[0]["pid"]]
    # the used one was killed as the call ended (close waits for it), two wait unused
    assert [w.proc for w in pool._killed] == [used]
    assert [w.proc for w in pool._idle] == [p for p in procs if p is not used]
    assert all(p.is_alive() for p in procs if p is not used)
    pool.close()
    assert not any(p.is_alive() for p in procs) and pool._idle == pool._killed == []
    assert all(p.exitcode is not None for p in procs)


def execute_short(task: Task) -> dict:
    if task.name == "die":
        os._exit(3)
    return {"name": task.name, "pid": os.getpid()}


def test_gathered_runs_take_about_the_gathering_interval():
    """Runs of 2 ms: four gathered (8 ms); runs too short to count: the most; runs of 10
    ms or more, none; always at least one below the limit."""
    assert gathered(0.002) == round(GATHER_EVERY_S / 0.002) == 4
    assert gathered(1e-7) == gathered(0.0) == GATHER_MOST
    assert gathered(GATHER_BELOW_S) == gathered(1.0) == 0
    assert gathered(0.0099) == 1 and DEPTH + gathered(0.0099) == DEPTH + 1


@pytest.mark.parametrize("workers", [1, 2])
def test_gathered_short_tasks_all_run_and_a_death_takes_only_its_own(workers):
    """With gather, short tasks queue up to GATHER_MOST deep behind the running one:
    every task runs once, a worker's death takes only its own task (those queued behind
    it run on the worker that replaces it), whatever the queue's depth was when it
    died."""
    names = [f"t{i}" for i in range(40)]
    names.insert(25, "die")
    pool = WorkerPool(get_context("fork"), workers, execute_short, init, died, split=split,
                      join=join, gather=True)
    try:
        out = [o for o in pool.run([Task(n, b"x") for n in names]) if o is not None]
    finally:
        pool.close()
    assert sorted(o["name"] for o in out) == sorted(names)
    assert [o["name"] for o in out if "died" in o] == ["die"]

"""The local worker pool's protocol: shared parts sent once, a worker holding a
second task, a dead worker's queued task run again (studies/workers.py)."""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from multiprocessing import get_context

import pytest

from taylor_npc.studies.workers import WorkerPool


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

"""One BLAS thread in a study's workers: set through the environment when the runner
starts without numpy (``taylor-npc run``), by threadpoolctl in each worker otherwise
(common/blas_threads.py, local_executor.one_blas_thread). Each case in a fresh
interpreter with the four variables unset: numpy loads its BLAS once per process."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from taylor_npc.common.blas_threads import THREAD_VARIABLES

SCRIPT = """
import json, os, sys
{before}
from taylor_npc.common.blas_threads import one_from_start, started_with_one
set_here = one_from_start()
import numpy
from multiprocessing import get_context
from threadpoolctl import threadpool_info
from taylor_npc.studies.execute import record_died
from taylor_npc.studies.local_executor import one_blas_thread
from taylor_npc.studies.workers import WorkerPool

def blas_threads():
    return sorted({{i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}})

def execute(task):
    return {{"threads": blas_threads(), "inherited": started_with_one()}}

pool = WorkerPool(get_context("fork"), 1, execute, one_blas_thread, record_died)
(worker,) = [o for o in pool.run(["t"]) if o is not None]
pool.close()
print(json.dumps({{"set_here": set_here, "runner": blas_threads(), "worker": worker,
                  "env": {{v: os.environ.get(v) for v in {variables!r}}}}}))
"""


def run(before: str = "", **env: str) -> dict:
    clean = {k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES}
    out = subprocess.run([sys.executable, "-c", SCRIPT.format(before=before,
                                                              variables=THREAD_VARIABLES)],
                         env={**clean, **env}, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.splitlines()[-1])


def test_a_runner_without_numpy_starts_its_blas_with_one_thread_and_forks_it_so():
    got = run()
    assert got["set_here"] is True
    assert got["env"] == {v: "1" for v in THREAD_VARIABLES}
    assert got["runner"] == [1]
    assert got["worker"] == {"threads": [1], "inherited": True}  # nothing set in the worker


def test_a_runner_with_numpy_loaded_leaves_it_to_each_worker():
    got = run(before="import numpy")
    assert got["set_here"] is False and got["env"] == {v: None for v in THREAD_VARIABLES}
    assert got["worker"] == {"threads": [1], "inherited": False}  # threadpoolctl's limit


@pytest.mark.parametrize("variable", THREAD_VARIABLES)
def test_a_thread_count_the_user_set_stays_theirs(variable):
    got = run(**{variable: "2"})
    assert got["set_here"] is False
    assert got["env"] == {v: ("2" if v == variable else None) for v in THREAD_VARIABLES}
    assert got["worker"] == {"threads": [1], "inherited": False}

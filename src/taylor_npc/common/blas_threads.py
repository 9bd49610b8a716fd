"""One BLAS and OpenMP thread in a study's runner from its start, for its workers.

A study's worker runs with one BLAS thread (:func:`taylor_npc.studies.local_executor.
one_blas_thread`): N workers on N cores with OpenBLAS's thread per core each
oversubscribed the machine. threadpoolctl sets it in each worker, and first finds the
libraries: the real path of every library the process has loaded (150 here, 30 ms of a
worker's start, as much as ten short runs). ``taylor-npc run`` asks for one thread
through the environment instead, before numpy loads its BLAS (:func:`one_from_start`):
the libraries start with one thread, and the workers it forks inherit them so.
"""

from __future__ import annotations

import os
import sys

__all__ = ["THREAD_VARIABLES", "one_from_start", "started_with_one"]

#: What OpenBLAS, OpenMP, MKL and BLIS read when they load (what threadpoolctl limits).
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
                    "BLIS_NUM_THREADS")

_ONE = False


def one_from_start() -> bool:
    """Set each of :data:`THREAD_VARIABLES` to 1 for this process and its children, if
    no BLAS is loaded yet (numpy not imported) and the environment sets none of them (a
    user's choice stays theirs; the workers then set one thread as before).

    Returns
    -------
    bool
        Whether it did (:func:`started_with_one` from then on).
    """
    global _ONE
    if "numpy" in sys.modules or any(v in os.environ for v in THREAD_VARIABLES):
        return _ONE
    for v in THREAD_VARIABLES:
        os.environ[v] = "1"
    _ONE = True
    return True


def started_with_one() -> bool:
    """True in a process (or a fork of one) whose BLAS and OpenMP libraries loaded after
    :func:`one_from_start` set them to one thread."""
    return _ONE

"""The garbage collector kept off the objects a long-lived process made before its work.

CPython's collector walks every tracked object in a full (oldest-generation) pass: in a
runner that has imported numpy, scipy, Optuna and fmpy that is about 35 ms, and such a
pass falls due about twice early in an optimisation, between two runs (measured: 57-79
ms of the driver's 48-trial overhead in the first study of a process, 7-9 ms with the
passes left out). Objects made before :func:`frozen_heap` are moved out of the
collector's reach (:func:`gc.freeze`) for its duration and given back after
(:func:`gc.unfreeze`), so only what the work itself makes is walked; garbage among the
objects frozen waits for the end of the block (nothing is lost or kept longer). A
process forked inside the block keeps them frozen for its whole life: its collections
never touch the pages it shares with its parent (copy-on-write), as Python's
documentation of :func:`gc.freeze` advises for a parent that forks workers.
"""

from __future__ import annotations

import gc
from contextlib import contextmanager
from typing import Iterator

__all__ = ["frozen_heap"]


#: How many :func:`frozen_heap` blocks are open in this process (a forked child inherits
#: the count of the blocks it was forked in, and its heap frozen with them).
_OPEN = 0


@contextmanager
def frozen_heap() -> Iterator[None]:
    """Leave the objects that exist now out of the collector's passes while the block
    lasts; nothing is done inside another such block, nor when the caller froze some
    already (theirs to undo).

    Whether some are frozen is asked only outside these blocks: ``gc.get_freeze_count``
    walks every frozen object (6 ms for the runner's 75,000), and the pool forks each
    worker inside a block.
    """
    global _OPEN
    if _OPEN or gc.get_freeze_count():
        _OPEN += 1
        try:
            yield
        finally:
            _OPEN -= 1
        return
    gc.freeze()
    _OPEN = 1
    try:
        yield
    finally:
        _OPEN -= 1
        gc.unfreeze()

"""frozen_heap: the heap frozen for a block, given back after; nested blocks and a
caller's own freeze left alone, without walking the frozen objects again."""

from __future__ import annotations

import gc

from taylor_npc.common import collector
from taylor_npc.common.collector import frozen_heap


def test_the_heap_is_frozen_for_the_block_and_given_back():
    assert gc.get_freeze_count() == 0
    with frozen_heap():
        frozen = gc.get_freeze_count()
        assert frozen > 0
        with frozen_heap():  # nested: nothing more, nothing undone at its end
            assert gc.get_freeze_count() == frozen
        assert gc.get_freeze_count() == frozen
    assert gc.get_freeze_count() == 0 and collector._OPEN == 0


def test_a_nested_block_does_not_count_the_frozen_objects(monkeypatch):
    counted = []
    real = gc.get_freeze_count
    monkeypatch.setattr(gc, "get_freeze_count", lambda: counted.append(1) or real())
    with frozen_heap():
        for _ in range(3):
            with frozen_heap():
                pass
    assert len(counted) == 1  # the outer block's question only


def test_a_callers_own_freeze_is_theirs_to_undo():
    gc.freeze()
    try:
        frozen = gc.get_freeze_count()
        with frozen_heap():
            assert gc.get_freeze_count() == frozen
        assert gc.get_freeze_count() == frozen  # not unfrozen by the block
    finally:
        gc.unfreeze()
    assert collector._OPEN == 0

"""frozen_heap: the heap frozen for a block, given back after; nested blocks and a
caller's own freeze left alone, without walking the frozen objects again."""

from __future__ import annotations

import gc

from taylor_npc.common import collector
from taylor_npc.common.collector import frozen_heap


def walked(obj: object) -> bool:
    """The collector's passes reach ``obj`` (gc.get_objects lists every tracked object
    outside the permanent generation, the frozen ones)."""
    return any(o is obj for o in gc.get_objects())


def test_the_heap_is_frozen_for_the_block_and_given_back():
    before = []
    with frozen_heap():
        assert not walked(before)
        inside = []
        with frozen_heap():  # nested: freezes nothing more, undoes nothing at its end
            assert walked(inside)
        assert not walked(before) and walked(inside)
    assert walked(before) and gc.get_freeze_count() == 0 and collector._OPEN == 0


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
    before = []
    gc.freeze()
    try:
        with frozen_heap():
            inside = []
            assert walked(inside)  # the block froze nothing more
        assert not walked(before)  # and gave nothing back
    finally:
        gc.unfreeze()
    assert walked(before) and collector._OPEN == 0

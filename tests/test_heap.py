"""The flight process's heap is frozen out of the garbage collector for the cycles."""

from __future__ import annotations

import gc

from fsw.runtime.heap import frozen_heap


def test_the_heap_is_frozen_inside_and_handed_back_after() -> None:
    before = gc.get_freeze_count()
    with frozen_heap():
        assert gc.get_freeze_count() > before          # what existed is out of the walks
        made = [[i] for i in range(1000)]              # what the run makes is collected as usual
        assert all(gc.is_tracked(m) for m in made)
    assert gc.get_freeze_count() == 0


def test_a_failure_inside_still_hands_the_heap_back() -> None:
    try:
        with frozen_heap():
            raise RuntimeError("a failed run")
    except RuntimeError:
        pass
    assert gc.get_freeze_count() == 0

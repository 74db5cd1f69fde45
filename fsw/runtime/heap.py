"""The flight process's heap during a run: what exists when the cycles start is frozen out of
Python's garbage collector.

A full (generation-2) collection walks every tracked object of the process: after the imports
(numpy, scipy, numba), the models and the gain table, those are so many that one collection is
long enough to make a control step slip when it lands inside one. Inside :func:`frozen_heap`
those objects are in the permanent generation: a full collection walks only what the run made,
and the young generations are collected as usual, so cyclic garbage made by the run is still
freed. On exit they are handed back to the collector.
"""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def frozen_heap() -> Iterator[None]:
    """Freeze the objects that exist now out of the garbage collector until the block ends."""
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()

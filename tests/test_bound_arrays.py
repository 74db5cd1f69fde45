"""Arrays a compiled call reads by address (fsw/bound_arrays.py): the views are the arrays'
memory, read and written; arrays a view by size would misread are refused, by name."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from fsw import tick_native
from fsw.bound_arrays import BoundArrays, complex_view, float_view


@njit(cache=False)
def _double_in_place(address, size):
    view = float_view(address, size)
    for i in range(size):
        view[i] *= 2.0
    return view.sum()


@njit(cache=False)
def _complex_sum(address, size):
    return complex_view(address, size).sum()


def test_a_view_at_a_bound_address_is_the_arrays_memory():
    a = np.arange(6.0).reshape(2, 3)
    c = np.array([1 + 2j, 3 - 1j])
    bound = BoundArrays((("a", a), ("c", c)))
    assert bound.names == ("a", "c") and bound.arrays[0] is a
    assert bound.words == (a.ctypes.data, 6, c.ctypes.data, 2)
    assert _double_in_place(*bound.words[:2]) == 30.0
    assert a.tolist() == [[0.0, 2.0, 4.0], [6.0, 8.0, 10.0]]      # written in place
    assert _complex_sum(*bound.words[2:]) == 4 + 1j


@pytest.mark.parametrize("bad, what", [
    (np.arange(12.0).reshape(3, 4)[:, ::2], "of shape (3, 2)"),     # not contiguous
    (np.arange(4, dtype=np.float32), "float32"),
    (np.arange(4), "int64"),
    ([1.0, 2.0], "list"),
])
def test_an_array_a_view_would_misread_is_refused_by_name(bad, what):
    with pytest.raises(ValueError, match=r"bound array 'ctx'.*" + what.replace("(", r"\(")
                       .replace(")", r"\)")):
        BoundArrays((("block", np.zeros(3)), ("ctx", bad)))


def test_the_compiled_tick_binds_the_laws_arrays_by_address():
    from config.assembly import build_executive
    from config.scenario import load_scenario
    from sim.engine.run import design_for

    sc = load_scenario("benchmark2d", {})
    ex = build_executive(sc, design_for(sc))
    tick = ex._compiled
    assert tick.bound.names == tick_native.BOUND
    law = ex.fsw.law
    lyap, cyc, _ = law._packed
    laws = (law._block, law._native.ctx, law._t0_rows, lyap, cyc, law._cwork)
    assert all(kept is own for kept, own in zip(tick.bound.arrays[:6], laws, strict=True))
    fixed = tick._last_args[0]
    at = len(tick_native.FIXED)
    assert tuple(fixed[at:].tolist()) == tick.bound.words


def test_bound_addresses_are_neither_copied_nor_pickled():
    """A copy would hand a compiled call the original's arrays (or, unpickled elsewhere, no
    memory of its own)."""
    import copy
    import pickle

    bound = BoundArrays((("block", np.zeros(3)),))
    for action in (copy.copy, copy.deepcopy, pickle.dumps):
        with pytest.raises(TypeError, match="bound arrays block: their addresses cannot be"):
            action(bound)

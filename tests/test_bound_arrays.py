"""Arrays a compiled call reads by address (fsw/native/bound_arrays.py): the views are the arrays'
memory, read and written; arrays a view by size would misread are refused, by name."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from fsw.executive import compiled_tick
from fsw.native.bound_arrays import BoundArrays, complex_view, float_view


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
    bound = BoundArrays((("a", a, np.float64), ("c", c, np.complex128)))
    assert bound.names == ("a", "c") and bound.arrays[0] is a
    assert bound.words == (a.ctypes.data, 6, 3, c.ctypes.data, 2, 2)
    assert _double_in_place(*bound.words[:2]) == 30.0
    assert a.tolist() == [[0.0, 2.0, 4.0], [6.0, 8.0, 10.0]]      # written in place
    assert _complex_sum(*bound.words[3:5]) == 4 + 1j


@pytest.mark.parametrize("bad, dtype, what", [
    (np.arange(12.0).reshape(3, 4)[:, ::2], np.float64, "of shape (3, 2)"),   # not contiguous
    (np.arange(4, dtype=np.float32), np.float64, "float32"),
    (np.arange(4), np.float64, "int64"),
    ([1.0, 2.0], np.float64, "list"),
    (np.zeros(4), np.complex128, "expected a C-contiguous complex128 array, got ndarray float64"),
    (np.zeros(4, dtype=np.int64), np.int64, "dtype int64 is not one a view takes"),
])
def test_an_array_a_view_would_misread_is_refused_by_name(bad, dtype, what):
    with pytest.raises(ValueError, match=r"bound array 'ctx'.*" + what.replace("(", r"\(")
                       .replace(")", r"\)")):
        BoundArrays((("block", np.zeros(3), np.float64), ("ctx", bad, dtype)))


def test_the_compiled_tick_binds_the_laws_arrays_by_address():
    from config.assembly import build_executive
    from config.plan import plan_of
    from config.scenario import load_scenario
    from sim.engine.run import design_for

    sc = load_scenario("benchmark2d", {})
    ex = build_executive(plan_of(sc), design_for(sc))
    tick = ex._compiled
    assert tick.bound.names == compiled_tick.BOUND
    law = ex.fsw.law
    lyap, cyc, _ = law._packed
    laws = (law._block, law._native.ctx, law._t0_rows, lyap, cyc, law._cwork)
    assert all(kept is own for kept, own in zip(tick.bound.arrays[:6], laws, strict=True))
    fixed = tick._last_args[0]
    at = len(compiled_tick.FIXED)
    assert tuple(fixed[at:].tolist()) == tick.bound.words


def test_bound_addresses_are_neither_copied_nor_pickled():
    """A copy would hand a compiled call the original's arrays (or, unpickled elsewhere, no
    memory of its own)."""
    import copy
    import pickle

    bound = BoundArrays((("block", np.zeros(3), np.float64),))
    for action in (copy.copy, copy.deepcopy, pickle.dumps):
        with pytest.raises(TypeError, match="bound arrays block: their addresses cannot be"):
            action(bound)


def test_a_bound_array_its_view_would_not_give_back_is_refused_by_name():
    n = 2
    good = (np.zeros(10), np.zeros(3), np.zeros((5, n, n)), np.zeros((5, 3, n, n), complex),
            np.zeros((5, 4)), np.zeros((2, n, n), complex), np.zeros(1), np.zeros(1))
    compiled_tick._check_bound(good, n)
    for name, bad in (("t0_rows", np.zeros((5, n, n + 1))), ("lyap", np.zeros((5, 2, n, n))),
                      ("cyc", np.zeros(20)), ("cwork", np.zeros((3, n, n))),
                      ("block", np.zeros((2, 5)))):
        arrays = list(good)
        arrays[compiled_tick.BOUND.index(name)] = bad
        with pytest.raises(ValueError, match=f"bound array '{name}' of shape"):
            compiled_tick._check_bound(tuple(arrays), n)

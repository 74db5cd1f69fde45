"""The 2-D benchmark's A(x) and B(x) compiled (:mod:`fsw.native.sdc`): the same entries as
:class:`fsw.plants.benchmark2d.Benchmark2D`'s A and B (A = [[1 − x1², 1], [1, −1 + x1²]],
B = I), for a compiled law step to call without the interpreter. No context (ctx unused)."""

from __future__ import annotations

from numba import carray, cfunc

from fsw.native.sdc import SIGNATURE


@cfunc(SIGNATURE, cache=True)
def a_native(xp, cp, op):
    """A(x) (2, 2) into ``op``."""
    x, out = carray(xp, (2,)), carray(op, (2, 2))
    s = x[0] * x[0]
    out[0, 0] = 1.0 - s
    out[0, 1] = 1.0
    out[1, 0] = 1.0
    out[1, 1] = -1.0 + s


@cfunc(SIGNATURE, cache=True)
def b_native(xp, cp, op):
    """B = I (2, 2) into ``op``."""
    out = carray(op, (2, 2))
    out[0, 0] = 1.0
    out[0, 1] = 0.0
    out[1, 0] = 0.0
    out[1, 1] = 1.0

"""B = [0; I] (6 × 3) compiled (:mod:`fsw.native.sdc`): a three-axis acceleration input on a
position–velocity state, the input matrix of the two-body plant and of the J2 tracking model."""

from __future__ import annotations

from numba import carray, cfunc

from fsw.native.sdc import SIGNATURE


@cfunc(SIGNATURE, cache=True)
def b_acceleration_input(xp, cp, op):
    """B = [0; I] (6, 3) into ``op`` (x and ctx unused)."""
    out = carray(op, (6, 3))
    for i in range(6):
        for j in range(3):
            out[i, j] = 1.0 if i == j + 3 else 0.0

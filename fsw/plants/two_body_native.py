"""The normalized two-body plant's A(x) compiled (:mod:`fsw.native.sdc`): A = [[0, I],
[−I/|r|³, 0]] (its B = [0; I] is :mod:`fsw.plants.acceleration_input_native`'s). |r| is summed
here in a loop, where the numpy method takes it from ``np.linalg.norm`` (a BLAS sum): the two
agree to the last bit or a few ulps, so runs on the compiled model agree with the numpy model
to rounding, not to the bit (docs/plant_api.md). No context (ctx unused)."""

from __future__ import annotations

import math

from numba import carray, cfunc

from fsw.native.sdc import SIGNATURE


@cfunc(SIGNATURE, cache=True)
def a_native(xp, cp, op):
    """A(x) (6, 6) into ``op``."""
    x, out = carray(xp, (6,)), carray(op, (6, 6))
    for i in range(6):
        for j in range(6):
            out[i, j] = 0.0
    r = math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
    g = -1.0 / r ** 3
    for i in range(3):
        out[i, 3 + i] = 1.0
        out[3 + i, i] = g

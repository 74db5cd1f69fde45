"""Compiled truth cycles (numba) of the built-in plants' own dynamics ẋ = f(x) + B(x) u, with
the running costs ½ xᵀQx and ½ uᵀRu integrated alongside: a whole flight cycle of RK4 steps in
one call, no allocation per stage.

Each kernel has the signature ``cycle(y, u, q, half_uru, h, substeps) -> y`` with y = [x, ½∫xᵀQx,
½∫uᵀRu] and is the same formula as :class:`sim.truth.plant_truth.PlantTruth`'s readable path
(``truth_kernel = "numpy"``); they agree to rounding (tests/test_truth.py). A user plant gets
the compiled path by giving its class a ``native_truth_cycle`` with this signature (a
``numba.njit`` function, see docs/plant_api.md); :data:`CYCLES` holds the built-in plants'.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _quad(x, q, n):
    """xᵀ Q x, as (x Q) x."""
    acc = 0.0
    for j in range(n):
        col = 0.0
        for i in range(n):
            col += x[i] * q[i, j]
        acc += col * x[j]
    return acc


@njit(cache=True)
def _benchmark2d_deriv(y, u, q, half_uru, out):
    x1, x2 = y[0], y[1]
    out[0] = x1 - x1 * x1 * x1 + x2 + u[0]
    out[1] = x1 + x1 * x1 * x2 - x2 + u[1]
    out[2] = 0.5 * _quad(y, q, 2)
    out[3] = half_uru


@njit(cache=True)
def benchmark2d_cycle(y, u, q, half_uru, h, substeps):
    """The seed's 2-D benchmark (eqs. 2.86–2.87), B = I."""
    k1, k2, k3, k4, tmp = (np.empty(4), np.empty(4), np.empty(4), np.empty(4), np.empty(4))
    y = y.copy()
    for _ in range(substeps):
        _benchmark2d_deriv(y, u, q, half_uru, k1)
        for j in range(4):
            tmp[j] = y[j] + (0.5 * h) * k1[j]
        _benchmark2d_deriv(tmp, u, q, half_uru, k2)
        for j in range(4):
            tmp[j] = y[j] + (0.5 * h) * k2[j]
        _benchmark2d_deriv(tmp, u, q, half_uru, k3)
        for j in range(4):
            tmp[j] = y[j] + h * k3[j]
        _benchmark2d_deriv(tmp, u, q, half_uru, k4)
        for j in range(4):
            y[j] = y[j] + (h / 6.0) * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    return y


@njit(cache=True)
def _two_body_deriv(y, u, q, half_uru, out):
    r = math.sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2])
    g = 1.0 / (r * r * r)
    for i in range(3):
        out[i] = y[3 + i]
        out[3 + i] = -y[i] * g + u[i]
    out[6] = 0.5 * _quad(y, q, 6)
    out[7] = half_uru


@njit(cache=True)
def two_body_cycle(y, u, q, half_uru, h, substeps):
    """Normalized two-body motion r̈ = −r/|r|³ + u (the consensus satellites), B = [0; I]."""
    k1, k2, k3, k4, tmp = (np.empty(8), np.empty(8), np.empty(8), np.empty(8), np.empty(8))
    y = y.copy()
    for _ in range(substeps):
        _two_body_deriv(y, u, q, half_uru, k1)
        for j in range(8):
            tmp[j] = y[j] + (0.5 * h) * k1[j]
        _two_body_deriv(tmp, u, q, half_uru, k2)
        for j in range(8):
            tmp[j] = y[j] + (0.5 * h) * k2[j]
        _two_body_deriv(tmp, u, q, half_uru, k3)
        for j in range(8):
            tmp[j] = y[j] + h * k3[j]
        _two_body_deriv(tmp, u, q, half_uru, k4)
        for j in range(8):
            y[j] = y[j] + (h / 6.0) * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    return y


#: Compiled cycles of the built-in plants, by plant name.
CYCLES = {"benchmark2d": benchmark2d_cycle, "two_body": two_body_cycle}


def cycle_for(plant):
    """The compiled cycle of ``plant`` (its class's ``native_truth_cycle``, else a built-in
    one), or None: the readable path runs."""
    return getattr(type(plant), "native_truth_cycle", None) or CYCLES.get(plant.name)

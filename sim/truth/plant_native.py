"""Compiled truth cycles (numba) of the built-in plants' own dynamics ẋ = f(x) + B(x) u, with
the running costs ½ xᵀQx and ½ uᵀRu integrated alongside: a whole flight cycle of RK4 steps in
one call, no allocation per stage.

Each kernel has the signature ``cycle(y, u, q, half_uru, h, substeps) -> y`` with y = [x, ½∫xᵀQx,
½∫uᵀRu] (its in-place twin ``cycle_into``, the same arguments, advances y itself and returns
nothing) and is the same formula as :class:`sim.truth.plant_truth.PlantTruth`'s readable path
(``truth_kernel = "numpy"``); they agree to rounding (tests/test_truth.py). A user plant gets
the compiled path by giving its class a ``native_truth_cycle`` with this signature (a
``numba.njit`` function, see docs/plant_api.md); the built-in plants' are picked for exactly their classes (:func:`cycle_for`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim.truth import integrators


@njit(cache=True)
def quad(x, q, n):
    """xᵀ Q x, as (x Q) x."""
    acc = 0.0
    for j in range(n):
        col = 0.0
        for i in range(n):
            col += x[i] * q[i, j]
        acc += col * x[j]
    return acc


@njit(cache=True)
def _half_quadratic_ordered(v, w):
    """½ (v W) v, summed in order."""
    return 0.5 * quad(v, w, v.shape[0])


def half_quadratic(v, w) -> float:
    """The compiled truths' ½ uᵀ R u of a held command: for up to 3 controls (every built-in
    plant) a compiled ordered sum, the same bits as the readable paths' BLAS products
    (:func:`sim.truth.integrators.half_quadratic`, tested) in a quarter of their time; beyond,
    those BLAS products themselves (an ordered sum differs from them in the last bits there)."""
    if v.shape[0] <= 3:
        return _half_quadratic_ordered(v, w)
    return integrators.half_quadratic(v, w)


BENCHMARK2D, TWO_BODY = 0, 1      # which right-hand side :func:`_deriv` evaluates


@njit(cache=True)
def _deriv(plant, y, u, q, half_uru, out):
    """ẏ of the built-in plant number ``plant`` (one branch per plant: one RK4 loop serves all,
    and each stays cacheable, which a function passed as an argument would not)."""
    if plant == BENCHMARK2D:                  # seed eqs. 2.86–2.87, B = I
        x1, x2 = y[0], y[1]
        out[0] = x1 - x1 * x1 * x1 + x2 + u[0]
        out[1] = x1 + x1 * x1 * x2 - x2 + u[1]
        n = 2
    else:                                     # normalized two-body, B = [0; I]
        r = math.sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2])
        g = 1.0 / (r * r * r)
        for i in range(3):
            out[i] = y[3 + i]
            out[3 + i] = -y[i] * g + u[i]
        n = 6
    out[n] = 0.5 * quad(y, q, n)
    out[n + 1] = half_uru


@njit(cache=True)
def _cycle(plant, y, u, q, half_uru, h, substeps):
    """:func:`_cycle_into` on a copy of ``y``, returned."""
    y = y.copy()
    _cycle_into(plant, y, u, q, half_uru, h, substeps)
    return y


@njit(cache=True)
def _cycle_into(plant, y, u, q, half_uru, h, substeps):
    """``substeps`` RK4 steps of plant number ``plant``, ``y`` advanced in place (no array is
    returned, so none is boxed on the way out of the compiled call)."""
    size = y.shape[0]
    k1, k2, k3, k4, tmp = (np.empty(size), np.empty(size), np.empty(size), np.empty(size),
                           np.empty(size))
    for _ in range(substeps):
        _deriv(plant, y, u, q, half_uru, k1)
        for j in range(size):
            tmp[j] = y[j] + (0.5 * h) * k1[j]
        _deriv(plant, tmp, u, q, half_uru, k2)
        for j in range(size):
            tmp[j] = y[j] + (0.5 * h) * k2[j]
        _deriv(plant, tmp, u, q, half_uru, k3)
        for j in range(size):
            tmp[j] = y[j] + h * k3[j]
        _deriv(plant, tmp, u, q, half_uru, k4)
        for j in range(size):
            y[j] = y[j] + (h / 6.0) * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


@njit(cache=True)
def benchmark2d_cycle(y, u, q, half_uru, h, substeps):
    """The seed's 2-D benchmark (eqs. 2.86–2.87), B = I."""
    return _cycle(BENCHMARK2D, y, u, q, half_uru, h, substeps)


@njit(cache=True)
def two_body_cycle(y, u, q, half_uru, h, substeps):
    """Normalized two-body motion r̈ = −r/|r|³ + u (the consensus satellites), B = [0; I]."""
    return _cycle(TWO_BODY, y, u, q, half_uru, h, substeps)


@njit(cache=True)
def benchmark2d_cycle_into(y, u, q, half_uru, h, substeps):
    """:func:`benchmark2d_cycle` advancing ``y`` in place."""
    _cycle_into(BENCHMARK2D, y, u, q, half_uru, h, substeps)


@njit(cache=True)
def two_body_cycle_into(y, u, q, half_uru, h, substeps):
    """:func:`two_body_cycle` advancing ``y`` in place."""
    _cycle_into(TWO_BODY, y, u, q, half_uru, h, substeps)


def _builtin_cycles() -> dict:
    """Built-in plant class -> (its cycle, its in-place twin)."""
    from fsw.plants.benchmark2d import Benchmark2D
    from fsw.plants.two_body import TwoBody

    return {Benchmark2D: (benchmark2d_cycle, benchmark2d_cycle_into),
            TwoBody: (two_body_cycle, two_body_cycle_into)}


def cycle_for(plant):
    """The compiled cycle of ``plant``: its class's ``native_truth_cycle``, else the built-in
    one of exactly that class (a subclass may have other dynamics: it runs the readable path
    unless it gives its own), else None: the readable path runs."""
    own = getattr(type(plant), "native_truth_cycle", None)
    return own if own is not None else _builtin_cycles().get(type(plant), (None, None))[0]


def cycle_into_for(plant):
    """The in-place twin of :func:`cycle_for`'s cycle, ``cycle_into(y, u, q, half_uru, h,
    substeps)`` advancing ``y`` itself: the built-in plants' (exactly their classes, and not
    when the class gives its own ``native_truth_cycle``), else None."""
    if getattr(type(plant), "native_truth_cycle", None) is not None:
        return None
    return _builtin_cycles().get(type(plant), (None, None))[1]

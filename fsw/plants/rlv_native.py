"""The RLV flight model's A(x) and B(x) compiled (:mod:`fsw.native.sdc`), four- and five-state:
the same expressions, in the same order, as :class:`fsw.plants.rlv.RlvDownrange`'s A and B
(x = [v, γ, h, (t,) α]; downrange units, per ft). ``ctx`` = [S/m, ρ0, CL0, CD0, K, g, H] of the
plant's parameters (:func:`context_of`)."""

from __future__ import annotations

import math

import numpy as np
from numba import carray, cfunc, njit

from fsw.native.sdc import SIGNATURE

#: the parameters in ``ctx``, in order
CONTEXT_KEYS = ("S_over_m", "rho0", "CL0", "CD0", "K", "g", "H")


def context_of(params) -> np.ndarray:
    """The ``ctx`` array of a plant's parameter mapping."""
    return np.array([float(params[k]) for k in CONTEXT_KEYS])


@njit(cache=True)
def _a_into(x, ctx, out):
    n = x.shape[0]
    a, rho0, cl0, cd0, k, g, scale = ctx[0], ctx[1], ctx[2], ctx[3], ctx[4], ctx[5], ctx[6]
    v, gamma, h, alpha = x[0], x[1], x[2], x[n - 1]
    c = math.cos(gamma)
    e = math.exp(-h / scale)
    eh = 1.0 / scale if h == 0.0 else -math.expm1(-h / scale) / h
    tan_over = 1.0 + gamma * gamma / 3.0 if abs(gamma) < 1e-6 else math.tan(gamma) / gamma
    ia = n - 1
    for i in range(n):
        for j in range(n):
            out[i, j] = 0.0
    out[0, 0] = -a * (rho0 * e * (cd0 + k * cl0 * cl0 * alpha * alpha) + rho0 * cd0) / (4.0 * c)
    out[0, 1] = -g * tan_over / v
    out[0, 2] = a * rho0 * cd0 * v * eh / (4.0 * c)
    out[0, ia] = -a * rho0 * e * k * cl0 * cl0 * v * alpha / (4.0 * c)
    out[1, 0] = -g / (v * v * v)
    out[1, 2] = -a * rho0 * cl0 * alpha * eh / (4.0 * c)
    out[1, ia] = a * rho0 * cl0 * (e + 1.0) / (4.0 * c)
    out[2, 1] = tan_over
    if n == 5:
        out[3, 0] = 1.0 / (v * v * c)


@njit(cache=True)
def _b_into(x, out):
    n = x.shape[0]
    for i in range(n):
        out[i, 0] = 0.0
    out[n - 1, 0] = 1.0 / (x[0] * math.cos(x[1]))


@cfunc(SIGNATURE, cache=True)
def a_native_5(xp, cp, op):
    """A(x) of the five-state model into ``op`` (5, 5)."""
    _a_into(carray(xp, (5,)), carray(cp, (7,)), carray(op, (5, 5)))


@cfunc(SIGNATURE, cache=True)
def b_native_5(xp, cp, op):
    """B(x) of the five-state model into ``op`` (5, 1)."""
    _b_into(carray(xp, (5,)), carray(op, (5, 1)))


@cfunc(SIGNATURE, cache=True)
def a_native_4(xp, cp, op):
    """A(x) of the four-state model into ``op`` (4, 4)."""
    _a_into(carray(xp, (4,)), carray(cp, (7,)), carray(op, (4, 4)))


@cfunc(SIGNATURE, cache=True)
def b_native_4(xp, cp, op):
    """B(x) of the four-state model into ``op`` (4, 1)."""
    _b_into(carray(xp, (4,)), carray(op, (4, 1)))

"""Fixed-step integrators for the truth (deterministic: same inputs, same bits)."""

from __future__ import annotations

from typing import Callable

import numpy as np

Derivative = Callable[[np.ndarray], np.ndarray]


def rk4_step(deriv: Derivative, y: np.ndarray, h: float) -> np.ndarray:
    """One classical fourth-order Runge–Kutta step of size ``h`` for the autonomous ẏ = deriv(y).

    Local error O(h⁵), global error O(h⁴) (measured in tests/test_truth.py).
    """
    k1 = deriv(y)
    k2 = deriv(y + (0.5 * h) * k1)
    k3 = deriv(y + (0.5 * h) * k2)
    k4 = deriv(y + h * k3)
    return y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def rk4_cycle(deriv: Derivative, y: np.ndarray, dt_ns: int, substeps: int) -> np.ndarray:
    """One flight cycle of ``dt_ns`` nanoseconds as ``substeps`` equal RK4 steps."""
    h = dt_ns * 1e-9 / substeps
    for _ in range(substeps):
        y = rk4_step(deriv, y, h)
    return y


def rk4_step_t(deriv: Callable[[float, np.ndarray], np.ndarray], t: float, y: np.ndarray,
               h: float) -> np.ndarray:
    """One classical RK4 step of size ``h`` from time ``t`` for the non-autonomous ẏ = deriv(t, y)."""
    k1 = deriv(t, y)
    k2 = deriv(t + 0.5 * h, y + (0.5 * h) * k1)
    k3 = deriv(t + 0.5 * h, y + (0.5 * h) * k2)
    k4 = deriv(t + h, y + h * k3)
    return y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def half_quadratic(v: np.ndarray, w: np.ndarray) -> float:
    """½ vᵀ W v, the running cost's integrand (½ uᵀ R u of a held command, once a cycle).

    Written ``v.dot(w).dot(v)``: the same BLAS products as ``v @ w @ v`` (the same bits, tested
    for 1 to 6 controls), with less call overhead on a few values. This is the readable paths';
    the compiled truths take :func:`sim.truth.plant_native.half_quadratic`."""
    return 0.5 * float(v.dot(w).dot(v))

"""The RLV truth's dynamics compiled (numba): a whole flight cycle of RK4 steps in one call, with
the X_f crossing located inside a step and the envelope checked after every step, as the
readable path (:class:`sim.truth.rlv.RlvTruth` with ``truth_kernel = "numpy"``) does; the two
agree to rounding (tests/test_rlv.py).

State y (8): [v ft/s, γ rad, h ft, X ft, α rad, t s, ∫½xᵀQx dX, ∫½uᵀRu dX]; parameters
``p`` = [ρ0, H, C_L0, C_D0, K, S/m, g].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim.truth.plant_native import quad

CONTINUE, TOUCHDOWN, ENVELOPE_EXIT = 0, 1, 2


@njit(cache=True)
def _deriv(y, u, half_uru, p, q, has_t, out, xf):
    v, gamma, h, alpha = y[0], y[1], y[2], y[4]
    rho = p[0] * math.exp(-h / p[1])
    cl = p[2] * alpha
    cd = p[3] + p[4] * cl * cl
    qa = 0.5 * rho * v * p[5]
    sg, cg = math.sin(gamma), math.cos(gamma)
    x_dot = v * cg
    xf[0], xf[1], xf[2] = y[0], y[1], y[2]
    if has_t:
        xf[3], xf[4] = y[5], y[4]
    else:
        xf[3] = y[4]
    acc = quad(xf, q, xf.shape[0])
    out[0] = -qa * v * cd - p[6] * sg
    out[1] = qa * cl - p[6] * cg / v
    out[2] = v * sg
    out[3] = x_dot
    out[4] = u
    out[5] = 1.0
    out[6] = 0.5 * acc * x_dot
    out[7] = half_uru * x_dot


@njit(cache=True)
def rlv_cycle(y, u, half_uru, p, q, has_t, h_s, substeps, x_final, h_tol, h_min):
    """Up to ``substeps`` RK4 steps of h_s (s) with α̇ = u held, ``y`` advanced in place (no
    array is returned, so none is boxed). Returns (status, h_min): status CONTINUE (all
    steps taken), TOUCHDOWN (y interpolated to X = X_f) or ENVELOPE_EXIT (y the first state
    outside: v ≤ 0, |γ| ≥ 90°, h ≤ −h_tol or not finite)."""
    n_flight = 5 if has_t else 4
    xf = np.empty(n_flight)
    k1, k2, k3, k4, tmp = np.empty(8), np.empty(8), np.empty(8), np.empty(8), np.empty(8)
    y_new = np.empty(8)
    for _ in range(substeps):
        _deriv(y, u, half_uru, p, q, has_t, k1, xf)
        for j in range(8):
            tmp[j] = y[j] + (0.5 * h_s) * k1[j]
        _deriv(tmp, u, half_uru, p, q, has_t, k2, xf)
        for j in range(8):
            tmp[j] = y[j] + (0.5 * h_s) * k2[j]
        _deriv(tmp, u, half_uru, p, q, has_t, k3, xf)
        for j in range(8):
            tmp[j] = y[j] + h_s * k3[j]
        _deriv(tmp, u, half_uru, p, q, has_t, k4, xf)
        for j in range(8):
            y_new[j] = y[j] + (h_s / 6.0) * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        if y_new[3] >= x_final:
            s = (x_final - y[3]) / (y_new[3] - y[3])
            for j in range(8):
                y[j] = y[j] + s * (y_new[j] - y[j])
            y[3] = x_final
            return TOUCHDOWN, h_min
        for j in range(8):
            y[j] = y_new[j]
        h_min = min(h_min, y[2])
        finite = True
        for j in range(8):
            if not math.isfinite(y[j]):
                finite = False
        if not (y[0] > 0.0 and abs(y[1]) < 0.5 * math.pi and y[2] > -h_tol and finite):
            return ENVELOPE_EXIT, h_min
    return CONTINUE, h_min

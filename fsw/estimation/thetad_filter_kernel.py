"""Compiled twin of the θ-D filter's propagation (:mod:`fsw.estimation.thetad_filter`, its
readable reference): the model's hold by the discrete law's compiled zero-order hold
(:func:`fsw.laws.thetad_discrete_kernel.zoh`), the mean moved by it, and the series of the dual
Riccati map around the table's row by the discrete law's compiled power-series pieces
(:func:`~fsw.laws.thetad_discrete_kernel.series_index`, ``coefficient_from``,
``stein_solve_into``) on the dual system: Φ_c = Φ0ᵀ + θ ΔΦᵀ, Γ_c = Hᵀ (no ΔΓ: H is constant),
M_d = 0, R_d = V. The guard and the positive-definite fall-back are the reference's.
Held to the reference by ``tests/test_twins.py`` (``sim/twins.py``: rtol).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fsw.laws.thetad_discrete_kernel import (coefficient_from, mm, series_index, solve_small,
                                             stein_solve_into, tmm, zoh)


@njit(cache=True, fastmath=False)
def positive_definite(p):
    """Whether the symmetric ``p`` has a Cholesky factor (every pivot positive)."""
    n = p.shape[0]
    low = np.zeros((n, n))
    for j in range(n):
        d = p[j, j]
        for k in range(j):
            d -= low[j, k] * low[j, k]
        if not d > 0.0:
            return False
        low[j, j] = np.sqrt(d)
        for i in range(j + 1, n):
            s = p[i, j]
            for k in range(j):
                s -= low[i, k] * low[j, k]
            low[i, j] = s / low[j, j]
    return True


@njit(cache=True, fastmath=False)
def propagate(a_x, b_x, x, u, h, phi0, q_d, H, V, p0, usable, lyap, n_terms, guard_on, p_out):
    """The mean after ``h`` (returned) and P̂⁻ of the row (into ``p_out``), with the model frozen
    at ``x`` (A(x) = ``a_x``, B(x) = ``b_x``); ``lyap`` the row's Stein factors (3, n, n).
    Returns (x̂⁻, terms used)."""
    n, p = H.shape[1], H.shape[0]
    phi, gamma = zoh(a_x, b_x, h)
    x_next = np.zeros(n)
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += phi[i, j] * x[j]
        for j in range(u.shape[0]):
            acc += gamma[i, j] * u[j]
        x_next[i] = acc
    p_out[:] = p0
    if n_terms == 1 or not usable:
        return x_next, 1
    phi_s = np.empty((2, n, n))
    phi_s[0] = phi0.T
    phi_s[1] = (phi - phi0).T
    gam_s = np.zeros((2, n, p))
    gam_s[0] = H.T
    m_d = np.zeros((n, p))
    terms = np.zeros((n_terms, n, n))
    terms[0] = p0
    pphi, pgam = np.empty((n_terms, n, n)), np.empty((n_terms, n, p))
    sw, xw = np.empty((n_terms, p, p)), np.empty((n_terms, p, n))
    yw, gw = np.empty((n_terms, p, p)), np.empty((n_terms, p, n))
    ht = np.ascontiguousarray(H.T)                    # S_0 = V + H P0 Hᵀ, Y_0 = S_0⁻¹
    s0 = V + tmm(ht, mm(p0, ht))
    y0 = solve_small(s0, np.eye(p))
    series_index(0, terms, phi_s, gam_s, V, m_d, y0, pphi, pgam, sw, xw, yw, gw)
    rhs, sym, term = np.empty((n, n)), np.empty((n, n)), np.empty((n, n))
    cwork = np.empty((3, n, n), dtype=np.complex128)
    partial = p0.copy()
    norm_prev = 0.0
    for a in range(n):
        for b in range(n):
            norm_prev += p0[a, b] * p0[a, b]
    norm_prev = np.sqrt(norm_prev)
    used = 1
    for i in range(1, n_terms):
        series_index(i, terms, phi_s, gam_s, V, m_d, y0, pphi, pgam, sw, xw, yw, gw)
        coefficient_from(i, phi_s, q_d, pphi, xw, gw, rhs)
        for a in range(n):
            for b in range(n):
                sym[a, b] = 0.5 * (rhs[a, b] + rhs[b, a])
        stein_solve_into(lyap[0], lyap[1], lyap[2], sym, cwork, term)
        norm = 0.0
        for a in range(n):
            for b in range(n):
                norm += term[a, b] * term[a, b]
        norm = np.sqrt(norm)
        if guard_on and not norm <= norm_prev:
            break
        terms[i] = term
        partial += term
        norm_prev = norm
        used = i + 1
        if i + 1 < n_terms:                           # P_i known: its pieces, for order i + 1
            series_index(i, terms, phi_s, gam_s, V, m_d, y0, pphi, pgam, sw, xw, yw, gw)
    for a in range(n):
        for b in range(n):
            sym[a, b] = 0.5 * (partial[a, b] + partial[b, a])
    if not positive_definite(sym):
        return x_next, 1
    p_out[:] = sym
    return x_next, used

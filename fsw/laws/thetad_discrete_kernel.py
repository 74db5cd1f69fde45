"""Compiled twin of the discrete θ-D step (:mod:`fsw.laws.thetad_discrete`, its readable
reference): the zero-order hold by a Padé-13 matrix exponential with scaling and squaring
(Higham 2005, the algorithm of scipy's ``expm`` at its highest degree; :func:`expm13` in
general, :func:`zoh` on the block structure of [A B; 0 0]), the series coefficients
Cn of the Riccati map by the same truncated power-series recursion, the Stein solves with the
row's factor, and the command. Deterministic; small temporaries only (n ≤ 12, m ≤ n).
Tested against the reference path (``tests/test_discrete.py``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Padé-13 coefficients and the 1-norm bound below which no scaling is needed (Higham 2005)
_B13 = np.array([64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
                 1187353796428800.0, 129060195264000.0, 10559470521600.0, 670442572800.0,
                 33522128640.0, 1323241920.0, 40840800.0, 960960.0, 16380.0, 182.0, 1.0])
_THETA13 = 5.371920351148152


@njit(cache=True, fastmath=False)
def mm(a, b):
    """a @ b by loops (small matrices: no BLAS call per product)."""
    n, k = a.shape
    m = b.shape[1]
    out = np.zeros((n, m))
    for i in range(n):
        for l in range(k):
            ail = a[i, l]
            if ail != 0.0:
                for j in range(m):
                    out[i, j] += ail * b[l, j]
    return out


@njit(cache=True, fastmath=False)
def tmm(a, b):
    """aᵀ @ b by loops."""
    k, n = a.shape
    m = b.shape[1]
    out = np.zeros((n, m))
    for l in range(k):
        for i in range(n):
            ali = a[l, i]
            if ali != 0.0:
                for j in range(m):
                    out[i, j] += ali * b[l, j]
    return out


@njit(cache=True, fastmath=False)
def solve_small(a, b):
    """x with a x = b (b a matrix): Gaussian elimination with partial pivoting, by loops."""
    n = a.shape[0]
    m = b.shape[1]
    lu = a.copy()
    x = b.copy()
    for c in range(n):
        p = c
        best = abs(lu[c, c])
        for r in range(c + 1, n):
            if abs(lu[r, c]) > best:
                best, p = abs(lu[r, c]), r
        if p != c:
            for j in range(n):
                lu[c, j], lu[p, j] = lu[p, j], lu[c, j]
            for j in range(m):
                x[c, j], x[p, j] = x[p, j], x[c, j]
        piv = lu[c, c]
        for r in range(c + 1, n):
            f = lu[r, c] / piv
            if f != 0.0:
                for j in range(c, n):
                    lu[r, j] -= f * lu[c, j]
                for j in range(m):
                    x[r, j] -= f * x[c, j]
    for c in range(n - 1, -1, -1):
        for j in range(m):
            acc = x[c, j]
            for l in range(c + 1, n):
                acc -= lu[c, l] * x[l, j]
            x[c, j] = acc / lu[c, c]
    return x


@njit(cache=True, fastmath=False)
def expm13(a):
    """e^a for a small square matrix: Padé 13 with scaling and squaring."""
    n = a.shape[0]
    norm = 0.0
    for j in range(n):
        col = 0.0
        for i in range(n):
            col += abs(a[i, j])
        norm = max(norm, col)
    s = 0
    if norm > _THETA13:
        s = int(np.ceil(np.log2(norm / _THETA13)))
    x = a / (2.0 ** s)
    ident = np.eye(n)
    x2 = mm(x, x)
    x4 = mm(x2, x2)
    x6 = mm(x4, x2)
    b = _B13
    u = mm(x, mm(x6, b[13] * x6 + b[11] * x4 + b[9] * x2)
           + b[7] * x6 + b[5] * x4 + b[3] * x2 + b[1] * ident)
    v = (mm(x6, b[12] * x6 + b[10] * x4 + b[8] * x2)
         + b[6] * x6 + b[4] * x4 + b[2] * x2 + b[0] * ident)
    r = solve_small(v - u, v + u)
    for _ in range(s):
        r = mm(r, r)
    return r


@njit(cache=True, fastmath=False)
def zoh(a, b, h):
    """(Φ, Γ) of (A, B) held over h: e^{[A B; 0 0] h} = [Φ Γ; 0 I], by :func:`expm13`'s Padé-13
    with scaling and squaring worked on the top block rows only (the bottom rows of every power
    of [A B; 0 0] are zero): n×(n+m) products and one n×n solve instead of (n+m)-sized ones."""
    n, m = b.shape
    norm = 0.0                                  # ‖[A B; 0 0] h‖₁
    for j in range(n + m):
        col = 0.0
        for i in range(n):
            col += abs(a[i, j] if j < n else b[i, j - n]) * h
        norm = max(norm, col)
    s = 0
    if norm > _THETA13:
        s = int(np.ceil(np.log2(norm / _THETA13)))
    scale = h / (2.0 ** s)
    x1 = np.zeros((n, n + m))                   # top rows of X = [A B; 0 0] h / 2^s
    for i in range(n):
        for j in range(n):
            x1[i, j] = a[i, j] * scale
        for j in range(m):
            x1[i, n + j] = b[i, j] * scale
    xa = np.ascontiguousarray(x1[:, :n])
    x2 = mm(xa, x1)                              # top rows of X², X⁴, X⁶
    x4 = mm(np.ascontiguousarray(x2[:, :n]), x2)
    x6 = mm(np.ascontiguousarray(x4[:, :n]), x2)
    c = _B13
    inner_u = c[13] * x6 + c[11] * x4 + c[9] * x2
    poly_u = mm(np.ascontiguousarray(x6[:, :n]), inner_u) + c[7] * x6 + c[5] * x4 + c[3] * x2
    u = mm(xa, poly_u) + c[1] * x1              # X (poly + c1 I): top rows
    inner_v = c[12] * x6 + c[10] * x4 + c[8] * x2
    v = mm(np.ascontiguousarray(x6[:, :n]), inner_v) + c[6] * x6 + c[4] * x4 + c[2] * x2
    for i in range(n):                          # + c0 I (its top rows)
        v[i, i] += c[0]
    # (V − U)⁻¹ (V + U) = [D⁻¹ (V1 + U1)  D⁻¹ 2 U2; 0 I], D = V1 − U1 (the bottom of V is c0 I)
    rhs = np.zeros((n, n + m))
    for i in range(n):
        for j in range(n):
            rhs[i, j] = v[i, j] + u[i, j]
        for j in range(m):
            rhs[i, n + j] = 2.0 * u[i, n + j]
    d = np.ascontiguousarray(v[:, :n] - u[:, :n])
    r = solve_small(d, rhs)
    for _ in range(s):                          # [R1 R2; 0 I]² = [R1² R1 R2 + R2; 0 I]
        r1 = np.ascontiguousarray(r[:, :n])
        sq = mm(r1, r)
        for i in range(n):
            for j in range(m):
                sq[i, n + j] += r[i, n + j]
        r = sq
    return np.ascontiguousarray(r[:, :n]), np.ascontiguousarray(r[:, n:])


@njit(cache=True, fastmath=False)
def sampled_cost(a, b, q, r, h):
    """(Q_d, M_d, R_d) of the continuous cost over a held sample h (Van Loan's block
    exponential, as :func:`fsw.gains.sampling.sampled_cost`)."""
    n, m = b.shape
    k = n + m
    big = np.zeros((2 * k, 2 * k))
    for i in range(n):
        for j in range(n):
            big[i, j] = -a[j, i] * h             # −Fᵀ
            big[k + i, k + j] = a[i, j] * h      # F
            big[i, k + j] = q[i, j] * h          # W
        for j in range(m):
            big[n + j, i] = -b[i, j] * h
            big[k + i, k + n + j] = b[i, j] * h
    for i in range(m):
        for j in range(m):
            big[n + i, k + n + j] = r[i, j] * h
    e = expm13(big)
    integral = tmm(np.ascontiguousarray(e[k:, k:]), np.ascontiguousarray(e[:k, k:]))
    integral = 0.5 * (integral + integral.T)
    return (np.ascontiguousarray(integral[:n, :n]), np.ascontiguousarray(integral[:n, n:]),
            np.ascontiguousarray(integral[n:, n:]))


@njit(cache=True, fastmath=False)
def riccati_coefficient(p, order, phi_s, gam_s, q_d, m_d, r_d):
    """The θ^order coefficient of F(P; θ) for the series P = p[0 … order] (p[order] set to
    zero by the caller), Φ = phi_s[0] + θ phi_s[1], Γ = gam_s[0] + θ gam_s[1]."""
    n = p.shape[1]
    m = gam_s.shape[2]
    k = order + 1
    pphi = np.zeros((k, n, n))
    pgam = np.zeros((k, n, m))
    for i in range(k):
        for j in range(max(0, i - 1), i + 1):
            pphi[i] += mm(p[j], phi_s[i - j])
            pgam[i] += mm(p[j], gam_s[i - j])
    s = np.zeros((k, m, m))
    x = np.zeros((k, m, n))
    s[0] += r_d
    x[0] += m_d.T
    for i in range(k):
        for j in range(0, min(i, 1) + 1):
            s[i] += tmm(gam_s[j], pgam[i - j])
            x[i] += tmm(gam_s[j], pphi[i - j])
    y = np.zeros((k, m, m))
    y[0] = solve_small(s[0], np.eye(m))
    for i in range(1, k):
        acc = np.zeros((m, m))
        for j in range(1, i + 1):
            acc += mm(s[j], y[i - j])
        y[i] = -mm(y[0], acc)
    gain = np.zeros((k, m, n))
    for i in range(k):
        for j in range(i + 1):
            gain[i] += mm(y[j], x[i - j])
    out = np.zeros((n, n))
    for j in range(max(0, order - 1), order + 1):
        out += tmm(phi_s[order - j], pphi[j])
    if order == 0:
        out += q_d
    for j in range(order + 1):
        out -= tmm(x[j], gain[order - j])
    return out


@njit(cache=True, fastmath=False)
def stein_solve(v, w, m_inv, c):
    """P with P − Φclᵀ P Φcl = C from the row's factor (as :func:`fsw.gains.lyapunov.solve`)."""
    n = c.shape[0]
    cv = np.zeros((n, n), dtype=np.complex128)        # C V
    for i in range(n):
        for l in range(n):
            cil = c[i, l]
            for j in range(n):
                cv[i, j] += cil * v[l, j]
    ct = np.zeros((n, n), dtype=np.complex128)        # (Vᵀ C V) ∘ M
    for i in range(n):
        for j in range(n):
            acc = 0.0 + 0.0j
            for l in range(n):
                acc += v[l, i] * cv[l, j]
            ct[i, j] = acc * m_inv[i, j]
    tw = np.zeros((n, n), dtype=np.complex128)        # (·) W
    for i in range(n):
        for l in range(n):
            til = ct[i, l]
            for j in range(n):
                tw[i, j] += til * w[l, j]
    out = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            acc = 0.0 + 0.0j
            for l in range(n):
                acc += w[l, i] * tw[l, j]
            out[i, j] = acc.real
    return out


@njit(cache=True, fastmath=False)
def command(p_hat, phi, gamma, r_d, m_d, y):
    """u = −(R_d + Γᵀ P̂ Γ)⁻¹ (Γᵀ P̂ Φ + M_dᵀ) y."""
    pg = mm(p_hat, gamma)
    rhs = mm(tmm(pg, phi) + m_d.T, y.reshape(-1, 1))
    return -solve_small(r_d + tmm(gamma, pg), rhs)[:, 0]


@njit(cache=True, fastmath=False)
def discrete_series(a_x, b_x, a_ref, b_ref, reference, h, p_next, phi0, gam0, q_d, m_d, r_d,
                    lyap_v, lyap_w, lyap_m, eps, usable, theta, theta_pow, n_req, guard_on, y,
                    contributions, norms):
    """One discrete θ-D step (the reference path's arithmetic, compiled). Fills
    ``contributions`` (n_terms, m) and ``norms`` (n_terms,); returns (terms_used, code):
    0 none, 1 truncated, 2 unusable. The last partial sum P̂ is returned too."""
    n = p_next.shape[0]
    phi, gamma = zoh(a_x, b_x, h)
    if reference:
        phi_r, gamma_r = zoh(a_ref, b_ref, h)
        phi = phi0 + (phi - phi_r)
        gamma = gam0 + (gamma - gamma_r)
    n_terms = contributions.shape[0]
    contributions[:] = 0.0
    norms[:] = 0.0
    p = np.zeros((n_terms + 1, n, n))
    p[0] = p_next
    s = 0.0
    for i in range(n):
        for j in range(n):
            s += p_next[i, j] * p_next[i, j]
    norms[0] = np.sqrt(s)
    u_prev = command(p_next, phi, gamma, r_d, m_d, y)
    contributions[0] = u_prev
    partial = p_next.copy()
    code, used = 0, 1
    if n_req > 1 and not usable:
        code, n_req = 2, 1
    if n_req > 1:
        phi_s = np.zeros((2, n, n))
        phi_s[0] = phi0
        phi_s[1] = (phi - phi0) / theta
        gam_s = np.zeros((2,) + gam0.shape)
        gam_s[0] = gam0
        gam_s[1] = (gamma - gam0) / theta
        for i in range(1, n_req):
            rhs = riccati_coefficient(p, i, phi_s, gam_s, q_d, m_d, r_d)
            term = stein_solve(lyap_v, lyap_w, lyap_m, eps[i - 1] * 0.5 * (rhs + rhs.T))
            s = 0.0
            for a in range(n):
                for b in range(n):
                    s += (theta_pow[i] * term[a, b]) ** 2
            norms[i] = np.sqrt(s)
            if guard_on and not (norms[i] <= norms[i - 1]):
                code = 1
                break
            p[i] = term
            partial = partial + theta_pow[i] * term
            u_next = command(partial, phi, gamma, r_d, m_d, y)
            contributions[i] = u_next - u_prev
            u_prev = u_next
            used = i + 1
    return used, code, partial

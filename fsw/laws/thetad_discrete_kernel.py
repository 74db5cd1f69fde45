"""Compiled twin of the discrete θ-D step (:mod:`fsw.laws.thetad_discrete`, its readable
reference): the zero-order hold by a Padé-13 matrix exponential with scaling and squaring
(Higham 2005, the algorithm of scipy's ``expm`` at its highest degree; :func:`expm13` in
general, :func:`zoh` on the block structure of [A B; 0 0]), the series coefficients
Cn of the Riccati map by the same truncated power-series recursion, built order by order into
arrays allocated once per step (:func:`series_index`), the Stein solves with the row's factor,
and the command. Deterministic; one m × m temporary per order, no other allocation in the
per-order loops.
Tested against the reference path (``tests/test_discrete.py``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fsw.native.sdc import call_sdc

#: Padé-13 coefficients and the 1-norm bound below which no scaling is needed (Higham 2005)
_B13 = np.array([64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
                 1187353796428800.0, 129060195264000.0, 10559470521600.0, 670442572800.0,
                 33522128640.0, 1323241920.0, 40840800.0, 960960.0, 16380.0, 182.0, 1.0])
_THETA13 = 5.371920351148152
#: lower Padé degrees (3, 5, 7, 9): coefficients b_0 … b_m and the 1-norm bounds θ_m below which
#: degree m is exact to double precision without scaling (Higham 2005, Table 2.3)
_B_LOW = (np.array([120.0, 60.0, 12.0, 1.0]),
          np.array([30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0]),
          np.array([17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0]),
          np.array([17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0,
                    2162160.0, 110880.0, 3960.0, 90.0, 1.0]))
_THETA_LOW = np.array([1.495585217958292e-2, 2.539398330063230e-1, 9.504178996162932e-1,
                       2.097847961257068e0])


@njit(cache=True, fastmath=False)
def mm(a, b):
    """a @ b by loops (small matrices: no BLAS call per product; :func:`_acc` into zeros)."""
    out = np.zeros((a.shape[0], b.shape[1]))
    _acc(out, a, b, 1.0)
    return out


@njit(cache=True, fastmath=False)
def tmm(a, b):
    """aᵀ @ b by loops (:func:`mm` on the transposed view: the same sums in the same order)."""
    return mm(a.T, b)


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
    if not np.isfinite(norm):                   # no finite exponential: NaN, not a raise
        return np.full((n, n), np.nan)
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
    if not np.isfinite(norm):                   # no finite hold: NaN (the flight software
        return np.full((n, n), np.nan), np.full((n, m), np.nan)   # holds its last command)
    for d in range(4):                          # a low degree when the norm allows it
        if norm <= _THETA_LOW[d]:
            return _zoh_low(a, b, h, _B_LOW[d])
    s = 0
    if norm > _THETA13:
        s = int(np.ceil(np.log2(norm / _THETA13)))
    x1 = _top_rows(a, b, h / (2.0 ** s))        # top rows of X = [A B; 0 0] h / 2^s
    k = n + m
    xa = x1[:, :n]
    x2, x4, x6 = np.zeros((n, k)), np.zeros((n, k)), np.zeros((n, k))
    _acc(x2, xa, x1, 1.0)                        # top rows of X², X⁴, X⁶
    _acc(x4, x2[:, :n], x2, 1.0)
    _acc(x6, x4[:, :n], x2, 1.0)
    c = _B13
    inner = np.empty((n, k))
    _combine(inner, x6, x4, x2, c[13], c[11], c[9], False)
    poly = np.zeros((n, k))
    _acc(poly, x6[:, :n], inner, 1.0)
    _combine(poly, x6, x4, x2, c[7], c[5], c[3], True)
    u = np.zeros((n, k))
    _acc(u, xa, poly, 1.0)                       # X (poly + c1 I): top rows
    for i in range(n):
        for j in range(k):
            u[i, j] = u[i, j] + c[1] * x1[i, j]
    _combine(inner, x6, x4, x2, c[12], c[10], c[8], False)
    v = np.zeros((n, k))
    _acc(v, x6[:, :n], inner, 1.0)
    _combine(v, x6, x4, x2, c[6], c[4], c[2], True)
    for i in range(n):                          # + c0 I (its top rows)
        v[i, i] += c[0]
    r = _pade_quotient(u, v, n, m)
    for _ in range(s):                          # [R1 R2; 0 I]² = [R1² R1 R2 + R2; 0 I]
        sq = np.zeros((n, k))
        _acc(sq, r[:, :n], r, 1.0)
        for i in range(n):
            for j in range(m):
                sq[i, n + j] += r[i, n + j]
        r = sq
    return np.ascontiguousarray(r[:, :n]), np.ascontiguousarray(r[:, n:])


@njit(cache=True, fastmath=False)
def _combine(out, x6, x4, x2, c6, c4, c2, add):
    """out = [out +] c6 X⁶ + c4 X⁴ + c2 X² elementwise, summed left to right as the array
    expressions were (so to the same bits), without their temporaries."""
    n, k = out.shape
    for i in range(n):
        for j in range(k):
            if add:
                out[i, j] = out[i, j] + c6 * x6[i, j] + c4 * x4[i, j] + c2 * x2[i, j]
            else:
                out[i, j] = c6 * x6[i, j] + c4 * x4[i, j] + c2 * x2[i, j]


@njit(cache=True, fastmath=False)
def _zoh_low(a, b, h, c):
    """:func:`zoh` by the Padé approximant of degree len(c) − 1 ∈ {3, 5, 7, 9} without scaling
    (‖[A B; 0 0] h‖₁ ≤ θ_m): U = X Σ_odd c_j X^(j−1), V = Σ_even c_j X^j on the top rows."""
    n, m = b.shape
    k = n + m
    half = (c.shape[0] - 1) // 2
    x1 = _top_rows(a, b, h)
    powers = np.zeros((half + 1, n, k))          # top rows of X^0 (= [I 0]), X², X⁴, …
    for i in range(n):
        powers[0, i, i] = 1.0
    _acc(powers[1], x1[:, :n], x1, 1.0)
    for q in range(2, half + 1):
        _acc(powers[q], powers[q - 1][:, :n], powers[1], 1.0)
    pu = np.zeros((n, k))                        # Σ_{j ≥ 3 odd} c_j X^(j−1)
    v = np.zeros((n, k))                         # Σ_{j even} c_j X^j
    for q in range(half + 1):                    # in loops, to the bits of the array sums
        p = powers[q]
        for i in range(n):
            for j in range(k):
                v[i, j] += c[2 * q] * p[i, j]
                if q >= 1:
                    pu[i, j] += c[2 * q + 1] * p[i, j]
    u = np.zeros((n, k))
    _acc(u, x1[:, :n], pu, 1.0)
    for i in range(n):
        for j in range(k):
            u[i, j] += c[1] * x1[i, j]
    r = _pade_quotient(u, v, n, m)
    return np.ascontiguousarray(r[:, :n]), np.ascontiguousarray(r[:, n:])


@njit(cache=True, fastmath=False)
def _top_rows(a, b, scale):
    """The top n rows of X = [A B; 0 0] · scale, (n, n + m)."""
    n, m = b.shape
    x1 = np.zeros((n, n + m))
    for i in range(n):
        for j in range(n):
            x1[i, j] = a[i, j] * scale
        for j in range(m):
            x1[i, n + j] = b[i, j] * scale
    return x1


@njit(cache=True, fastmath=False)
def _pade_quotient(u, v, n, m):
    """Top rows of (V − U)⁻¹ (V + U) from the top rows of U and V: [D⁻¹ (V1 + U1)  D⁻¹ 2 U2],
    D = V1 − U1 (the bottom rows of V are c0 I, those of U zero)."""
    rhs = np.zeros((n, n + m))
    for i in range(n):
        for j in range(n):
            rhs[i, j] = v[i, j] + u[i, j]
        for j in range(m):
            rhs[i, n + j] = 2.0 * u[i, n + j]
    return solve_small(np.ascontiguousarray(v[:, :n] - u[:, :n]), rhs)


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
def stein_solve(v, w, m_inv, c):
    """P with P − Φclᵀ P Φcl = C from the row's factor (as :func:`fsw.gains.lyapunov.solve`)."""
    n = c.shape[0]
    out = np.zeros((n, n))
    stein_solve_into(v, w, m_inv, c, np.zeros((3, n, n), dtype=np.complex128), out)
    return out


@njit(cache=True, fastmath=False)
def stein_solve_into(v, w, m_inv, c, cwork, out):
    """:func:`stein_solve` into ``out`` with ``cwork`` (3, n, n) complex scratch."""
    n = c.shape[0]
    cv, ct, tw = cwork[0], cwork[1], cwork[2]
    for i in range(n):                                # C V
        for j in range(n):
            acc = 0.0 + 0.0j
            for l in range(n):
                acc += c[i, l] * v[l, j]
            cv[i, j] = acc
    for i in range(n):                                # (Vᵀ C V) ∘ M
        for j in range(n):
            acc = 0.0 + 0.0j
            for l in range(n):
                acc += v[l, i] * cv[l, j]
            ct[i, j] = acc * m_inv[i, j]
    for i in range(n):                                # (·) W
        for j in range(n):
            acc = 0.0 + 0.0j
            for l in range(n):
                acc += ct[i, l] * w[l, j]
            tw[i, j] = acc
    for i in range(n):                                # Wᵀ (·)
        for j in range(n):
            acc = 0.0 + 0.0j
            for l in range(n):
                acc += w[l, i] * tw[l, j]
            out[i, j] = acc.real


@njit(cache=True, fastmath=False)
def _acc(out, a, b, alpha):
    """out += alpha · a @ b (loops, no allocation)."""
    n, k = a.shape
    m = b.shape[1]
    for i in range(n):
        for l in range(k):
            ail = alpha * a[i, l]
            if ail != 0.0:
                for j in range(m):
                    out[i, j] += ail * b[l, j]


@njit(cache=True, fastmath=False)
def _tacc(out, a, b, alpha):
    """out += alpha · aᵀ @ b (loops, no allocation; the same sums in the same order as
    :func:`_acc` on the transposed view)."""
    _acc(out, a.T, b, alpha)


@njit(cache=True, fastmath=False)
def series_index(i, p, phi_s, gam_s, r_d, m_d, y0, pphi, pgam, s, x, y, g):
    """The θ^i coefficients of the pieces of F(P; θ) (the reference path's
    :func:`fsw.laws.thetad_discrete.riccati_map_series`), from P's
    coefficients p[0 … i] and the pieces' coefficients below i (already in the arrays):
    PΦ, PΓ, S = R_d + ΓᵀPΓ, X = ΓᵀPΦ + M_dᵀ, Y = S⁻¹ (``y0`` = S_0⁻¹) and the gain G = Y X."""
    pphi[i] = 0.0
    pgam[i] = 0.0
    s[i] = 0.0
    x[i] = 0.0
    y[i] = 0.0
    g[i] = 0.0
    if i >= 1:
        _acc(pphi[i], p[i - 1], phi_s[1], 1.0)
        _acc(pgam[i], p[i - 1], gam_s[1], 1.0)
    _acc(pphi[i], p[i], phi_s[0], 1.0)
    _acc(pgam[i], p[i], gam_s[0], 1.0)
    if i == 0:
        s[0] += r_d
        x[0] += m_d.T
    _tacc(s[i], gam_s[0], pgam[i], 1.0)
    _tacc(x[i], gam_s[0], pphi[i], 1.0)
    if i >= 1:
        _tacc(s[i], gam_s[1], pgam[i - 1], 1.0)
        _tacc(x[i], gam_s[1], pphi[i - 1], 1.0)
    if i == 0:
        y[0] += y0
    else:
        acc = np.zeros_like(y0)
        for j in range(1, i + 1):
            _acc(acc, s[j], y[i - j], 1.0)
        _acc(y[i], y0, acc, -1.0)
    for j in range(i + 1):
        _acc(g[i], y[j], x[i - j], 1.0)


@njit(cache=True, fastmath=False)
def coefficient_from(i, phi_s, q_d, pphi, x, g, out):
    """C_i = the θ^i coefficient of F(P; θ) from the pieces' coefficients 0 … i (the i-th
    computed with P's i-th coefficient zero): Σ Φᵀ PΦ (+ Q_d at i = 0) − Σ Xᵀ G."""
    out[:] = 0.0
    for j in range(max(0, i - 1), i + 1):
        _tacc(out, phi_s[i - j], pphi[j], 1.0)
    if i == 0:
        out += q_d
    for j in range(i + 1):
        _tacc(out, x[j], g[i - j], -1.0)


@njit(cache=True, fastmath=False)
def command_into(p_hat, phi, gamma, r_d, m_d, y, pg, sm, rhs):
    """u = −(R_d + Γᵀ P̂ Γ)⁻¹ (Γᵀ P̂ Φ + M_dᵀ) y with scratch ``pg`` (n, m), ``sm`` (m, m),
    ``rhs`` (m, 1)."""
    n, m = gamma.shape
    pg[:] = 0.0
    _acc(pg, p_hat, gamma, 1.0)
    sm[:] = r_d
    _tacc(sm, gamma, pg, 1.0)
    for a in range(m):
        acc = 0.0
        for j in range(n):
            row = m_d[j, a]
            for l in range(n):
                row += pg[l, a] * phi[l, j]
            acc += row * y[j]
        rhs[a, 0] = acc
    return -solve_small(sm, rhs)[:, 0]


@njit(cache=True, fastmath=False)
def held_state(a, b, x, u, h):
    """Φ x + Γ u, (Φ, Γ) = :func:`zoh` of (A, B) over h: the frozen model's state after h with u
    held (:mod:`fsw.laws.sample_point`'s prediction; the readable one is
    :func:`fsw.gains.sampling.held_state`)."""
    phi, gamma = zoh(a, b, h)
    n, m = b.shape
    out = np.zeros(n)
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += phi[i, j] * x[j]
        for j in range(m):
            acc += gamma[i, j] * u[j]
        out[i] = acc
    return out


@njit(cache=True, fastmath=False)
def discrete_step_native(sdc, ctx, x, u_prev, half, p_next, real_rows, cplx_rows, k,
                         flags, params, theta_pow, y, contributions, norms):
    """:func:`discrete_step` with A and B evaluated here by the plant's compiled functions
    (:mod:`fsw.native.sdc`: ``sdc`` = their addresses [A, B], over the context ``ctx``): at the linearization
    point — x itself when ``half`` is 0, else :func:`held_state` over ``half`` from A(x), B(x)
    with ``u_prev`` (:mod:`fsw.laws.sample_point`) — and, with a reference model
    (``flags[0]``), at the reference (state 0). One compiled call from state to command."""
    n = x.shape[0]
    m = contributions.shape[1]
    a_x, b_x = np.empty((n, n)), np.empty((n, m))
    point = x
    if half > 0.0:
        call_sdc(sdc[0], x, ctx, a_x)
        call_sdc(sdc[1], x, ctx, b_x)
        point = held_state(a_x, b_x, x, u_prev, half)
        if not np.all(np.isfinite(point)):      # an overflow: the sample's start instead
            point = x
    call_sdc(sdc[0], point, ctx, a_x)
    call_sdc(sdc[1], point, ctx, b_x)
    a_ref, b_ref = a_x, b_x
    if flags[0] != 0:
        zero = np.zeros(n)
        a_ref, b_ref = np.empty((n, n)), np.empty((n, m))
        call_sdc(sdc[0], zero, ctx, a_ref)
        call_sdc(sdc[1], zero, ctx, b_ref)
    return _discrete_step(a_x, b_x, a_ref, b_ref, p_next, real_rows, cplx_rows, k, flags, params,
                          theta_pow, y, contributions, norms)


@njit(cache=True, fastmath=False)
def carried_p0(p_row, a0, g0, q, r, h):
    """P0 carried back over ``h`` from a row where it is ``p_row``: one step of the discrete
    Riccati recursion of the split (a0, g0) and the cost (q, r) sampled over h (the compiled
    twin of :func:`fsw.gains.sampling.sample` then :func:`fsw.gains.discrete_riccati.
    riccati_step`, as :meth:`fsw.laws.thetad_discrete.DiscreteThetaDLaw.p_next` uses them)."""
    phi, gamma = zoh(a0, g0, h)
    q_d, m_d, r_d = sampled_cost(a0, g0, q, r, h)
    n, m = gamma.shape
    pg = mm(p_row, gamma)                        # P Γ
    s = r_d + tmm(gamma, pg)                     # R_d + Γᵀ P Γ
    rhs = tmm(pg, phi)                           # Γᵀ P Φ + M_dᵀ
    for i in range(m):
        for j in range(n):
            rhs[i, j] += m_d[j, i]
    k = solve_small(s, rhs)
    cross = tmm(phi, pg) + m_d                   # Φᵀ P Γ + M_d
    p = tmm(phi, mm(p_row, phi)) + q_d - mm(cross, k)
    return 0.5 * (p + p.T)


def pack_rows(tab) -> tuple[np.ndarray, np.ndarray]:
    """The per-row matrices of a discrete table in two stacks, so that a step passes two
    arrays and a row index instead of ten row slices (each argument of a compiled call costs
    type checks): real (N, L) = [Φ0 | Γ0 | Q_d | M_d | R_d | ε | usable] flattened per row, and
    complex (N, 3, n, n) = [V, W, M] of the Stein factor."""
    rows = len(tab["phi0"])
    parts = [np.asarray(tab[name]).reshape(rows, -1)
             for name in ("phi0", "gamma0", "q_d", "m_d", "r_d", "eps")]
    parts.append(np.asarray(tab["usable"], dtype=float)[:rows, None])
    real = np.ascontiguousarray(np.hstack(parts))
    cplx = np.ascontiguousarray(np.stack([tab["lyap_v"], tab["lyap_w"], tab["lyap_m"]], axis=1),
                                dtype=np.complex128)
    return real, cplx


@njit(cache=True, fastmath=False)
def discrete_step(a_x, b_x, a_ref, b_ref, p_next, real_rows, cplx_rows, k, flags, params,
                  theta_pow, y, contributions, norms):
    """:func:`_discrete_step` as its own compiled function (the callback path's entry: A and B
    evaluated by the caller)."""
    return _discrete_step(a_x, b_x, a_ref, b_ref, p_next, real_rows, cplx_rows, k, flags, params,
                          theta_pow, y, contributions, norms)


@njit(inline="always", cache=True, fastmath=False)
def _discrete_step(a_x, b_x, a_ref, b_ref, p_next, real_rows, cplx_rows, k, flags, params,
                   theta_pow, y, contributions, norms):
    """One discrete θ-D step (the reference path's arithmetic, compiled) on row ``k`` of the
    stacks of :func:`pack_rows`; ``flags`` = [reference, n_req, guard_on], ``params`` = [h, θ].
    Fills ``contributions`` (n_terms, m) and ``norms`` (n_terms,); returns (terms_used, code,
    P̂): code 0 none, 1 truncated, 2 unusable; P̂ the last partial sum.

    The series coefficients are built order by order (:func:`series_index`): the pieces of
    F(P; θ) at order i are computed once with P_i = 0 for C_i, and once more with the solved
    P_i for the orders after it, into arrays allocated once per step.

    One function, not a row-unpacking wrapper around the series, and inlined in numba's IR
    into its two entries (:func:`discrete_step`, the callback path's; :func:`discrete_step_native`):
    numba compiles a called function on its own and re-optimizes its whole code in every
    compiled caller, so each layer costs a cold cache the series' compile again; inlined, a
    run compiles the step once, in the entry it calls."""
    n, m = b_x.shape
    row = real_rows[k]
    o = 0
    phi0 = np.ascontiguousarray(row[o:o + n * n].reshape(n, n))
    o += n * n
    gam0 = np.ascontiguousarray(row[o:o + n * m].reshape(n, m))
    o += n * m
    q_d = np.ascontiguousarray(row[o:o + n * n].reshape(n, n))
    o += n * n
    m_d = np.ascontiguousarray(row[o:o + n * m].reshape(n, m))
    o += n * m
    r_d = np.ascontiguousarray(row[o:o + m * m].reshape(m, m))
    o += m * m
    n_eps = row.shape[0] - o - 1
    eps = row[o:o + n_eps]
    usable = row[o + n_eps] != 0.0
    lyap_v, lyap_w, lyap_m = cplx_rows[k, 0], cplx_rows[k, 1], cplx_rows[k, 2]
    reference, h, theta = flags[0] != 0, params[0], params[1]
    n_req, guard_on = flags[1], flags[2] != 0
    phi, gamma = zoh(a_x, b_x, h)
    if reference:
        phi_r, gamma_r = zoh(a_ref, b_ref, h)
        phi = phi0 + (phi - phi_r)
        gamma = gam0 + (gamma - gamma_r)
    n_terms = contributions.shape[0]
    contributions[:] = 0.0
    norms[:] = 0.0
    pg, sm, rhs = np.zeros((n, m)), np.zeros((m, m)), np.zeros((m, 1))
    s = 0.0
    for i in range(n):
        for j in range(n):
            s += p_next[i, j] * p_next[i, j]
    norms[0] = np.sqrt(s)
    u_prev = command_into(p_next, phi, gamma, r_d, m_d, y, pg, sm, rhs)
    contributions[0] = u_prev
    partial = p_next.copy()
    code, used = 0, 1
    if n_req > 1 and not usable:
        code, n_req = 2, 1
    if n_req > 1:
        phi_s = np.empty((2, n, n))
        phi_s[0] = phi0
        phi_s[1] = (phi - phi0) / theta
        gam_s = np.empty((2, n, m))
        gam_s[0] = gam0
        gam_s[1] = (gamma - gam0) / theta
        p = np.zeros((n_terms, n, n))
        p[0] = p_next
        pphi, pgam = np.empty((n_terms, n, n)), np.empty((n_terms, n, m))
        sw, xw = np.empty((n_terms, m, m)), np.empty((n_terms, m, n))
        yw, gw = np.empty((n_terms, m, m)), np.empty((n_terms, m, n))
        s0 = r_d.copy()                                # S_0 = R_d + Γ0ᵀ P0 Γ0, Y_0 = S_0⁻¹
        pg[:] = 0.0
        _acc(pg, p_next, gam0, 1.0)
        _tacc(s0, gam0, pg, 1.0)
        y0 = solve_small(s0, np.eye(m))
        series_index(0, p, phi_s, gam_s, r_d, m_d, y0, pphi, pgam, sw, xw, yw, gw)
        rhs_i, sym, term = np.empty((n, n)), np.empty((n, n)), np.empty((n, n))
        cwork = np.empty((3, n, n), dtype=np.complex128)
        for i in range(1, n_req):
            series_index(i, p, phi_s, gam_s, r_d, m_d, y0, pphi, pgam, sw, xw, yw, gw)
            coefficient_from(i, phi_s, q_d, pphi, xw, gw, rhs_i)
            scale = eps[i - 1] * 0.5
            for a in range(n):
                for b in range(n):
                    sym[a, b] = scale * (rhs_i[a, b] + rhs_i[b, a])
            stein_solve_into(lyap_v, lyap_w, lyap_m, sym, cwork, term)
            s = 0.0
            for a in range(n):
                for b in range(n):
                    s += (theta_pow[i] * term[a, b]) ** 2
            norms[i] = np.sqrt(s)
            if guard_on and not (norms[i] <= norms[i - 1]):
                code = 1
                break
            p[i] = term
            for a in range(n):
                for b in range(n):
                    partial[a, b] += theta_pow[i] * term[a, b]
            u_next = command_into(partial, phi, gamma, r_d, m_d, y, pg, sm, rhs)
            contributions[i] = u_next - u_prev
            u_prev = u_next
            used = i + 1
            if i + 1 < n_req:                          # P_i known: its pieces, for order i + 1
                series_index(i, p, phi_s, gam_s, r_d, m_d, y0, pphi, pgam, sw, xw, yw, gw)
    return used, code, partial

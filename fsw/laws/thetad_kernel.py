"""Compiled (numba) kernel of the θ-D online step: the same recursion as
:meth:`fsw.laws.thetad.ThetaDLaw._series_numpy`, in explicit loops over preallocated buffers.

Why: for n ≤ 10 the numpy path is dominated by per-call overhead, which each of a step's many
small products pays. The kernel does the same arithmetic with no allocation and no Python dispatch
inside the step. Its loops sum in a fixed order, so it is deterministic (same inputs, same bits),
but that order differs from BLAS's: kernel and numpy results agree to ~1e-15 relative, not
bit for bit (tests/test_thetad_kernel.py measures it; docs/method.md states it).

Every kernel takes ``sizes`` first: a tuple of two tuples whose *lengths* are the plant's n
states and m controls (:func:`sizes_of`). A tuple's length is part of its numba type, so numba
compiles (and caches) one version of the kernels for each (n, m), in which every loop bound is
a constant: the compiler unrolls and schedules the small loops, which it cannot do with a bound
read from an array's shape. The arithmetic and its order are the same, so are the bits. The
kernels trust that the vectors and matrices they are given have those sizes (callers check:
``ThetaDLaw.step``, the compiled tick); each new (n, m) costs a first compile, once per machine
(cached on disk).

Guard codes returned: 0 none, 1 truncated (series stopped decreasing or not finite),
2 cycle unusable (T0 only).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fsw.native.sdc import call_sdc
from fsw.laws.rules import t0_origin_native

GUARD_CODE_NONE = 0
GUARD_CODE_TRUNCATED = 1
GUARD_CODE_UNUSABLE = 2


def sizes_of(n: int, m: int) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """The kernels' ``sizes`` argument for n states and m controls (module docstring)."""
    return (0,) * n, (0,) * m


@njit(cache=True, fastmath=False)
def _mm(sizes, a, b, out):  # out = a @ b (real, n × n)
    n = len(sizes[0])
    for i in range(n):
        for j in range(n):
            s = 0.0
            for l in range(n):
                s += a[i, l] * b[l, j]
            out[i, j] = s


@njit(cache=True, fastmath=False)
def _add_mmm(sizes, a, b, c, tmp, acc):  # acc += a @ b @ c (real, n × n)
    _mm(sizes, a, b, tmp)
    n = len(sizes[0])
    for i in range(n):
        for j in range(n):
            s = 0.0
            for l in range(n):
                s += tmp[i, l] * c[l, j]
            acc[i, j] += s


@njit(cache=True, fastmath=False)
def _lyap_solve(sizes, v, w, m, c, ctmp, ctmp2, out):
    """out = Re(Wᵀ ((Vᵀ C V) ∘ M) W) for real C."""
    n = len(sizes[0])
    for i in range(n):            # ctmp = Vᵀ C
        for j in range(n):
            s = 0j
            for l in range(n):
                s += v[l, i] * c[l, j]
            ctmp[i, j] = s
    for i in range(n):            # ctmp2 = (ctmp V) ∘ M
        for j in range(n):
            s = 0j
            for l in range(n):
                s += ctmp[i, l] * v[l, j]
            ctmp2[i, j] = s * m[i, j]
    for i in range(n):            # ctmp = Wᵀ ctmp2
        for j in range(n):
            s = 0j
            for l in range(n):
                s += w[l, i] * ctmp2[l, j]
            ctmp[i, j] = s
    for i in range(n):            # out = Re(ctmp W)
        for j in range(n):
            s = 0.0
            for l in range(n):
                s += ctmp[i, l].real * w[l, j].real - ctmp[i, l].imag * w[l, j].imag
            out[i, j] = s


@njit(cache=True, fastmath=False)
def _contribute(sizes, term, scale, x, rb, tx, row):
    """row = −R⁻¹Bᵀ (scale·term) x; returns ‖row‖₂ (the guard's "control" measure)."""
    n, m = len(sizes[0]), len(sizes[1])
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += term[i, j] * x[j]
        tx[i] = scale * s
    size = 0.0
    for i in range(m):
        s = 0.0
        for j in range(n):
            s += rb[i, j] * tx[j]
        row[i] = -s
        size += s * s
    return np.sqrt(size)


@njit(cache=True, fastmath=False)
def _fro(sizes, a):
    n = len(sizes[0])
    s = 0.0
    for i in range(n):
        for j in range(n):
            s += a[i, j] * a[i, j]
    return np.sqrt(s)


def pack_table(tab: dict, m: int, lyap: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Repack gain-table arrays for the kernel (once, at law construction).

    Numba's dispatcher converts every array argument at every call, so the kernel takes few,
    packed arrays:

    * ``lyap`` (N, 3, n, n) complex: V, W, M of each cycle, adjacent in memory;
    * ``cyc`` (N, 1 + n_terms−1): column 0 = usable (1.0/0.0), then ε_1 … ε_(n_terms−1);
    * ``mats`` (5, n, n): A0, g0, R⁻¹, g0R⁻¹, G0, zero-padded to n×n (m ≤ n is required).
    """
    t0 = tab["T0"]
    n = t0.shape[1]
    if m > n:
        raise ValueError(f"the compiled kernel needs m <= n (m = {m}, n = {n}); use kernel='numpy'")
    if lyap is None:                   # a table's own stack (GainTable.lyap_stack) is this already
        lyap = np.ascontiguousarray(np.stack([tab["lyap_v"], tab["lyap_w"], tab["lyap_m"]],
                                             axis=1))
    cyc = np.ascontiguousarray(np.column_stack([tab["usable"].astype(float), tab["eps"]]))
    mats = np.zeros((5, n, n))
    g0, r_inv = tab["g0"], tab["r_inv"]
    mats[0] = tab["a0"]
    mats[1, :, :m] = g0
    mats[2, :m, :m] = r_inv
    mats[3, :, :m] = g0 @ r_inv
    mats[4] = g0 @ r_inv @ g0.T
    return lyap, cyc, mats


def make_buffers(n: int, n_terms: int, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Caller-owned buffers: terms (n_terms, n, n), out (n_terms + 1, m + 1) = [contributions |
    norms] per term and, in the last row, the command u (the used shares summed in order),
    real work (8, n, n), complex work (2, n, n)."""
    return (np.zeros((n_terms, n, n)), np.zeros((n_terms + 1, m + 1)), np.zeros((8, n, n)),
            np.zeros((2, n, n), dtype=complex))


@njit(cache=True, fastmath=False)
def thetad_series(sizes, k, x, y, a_x, b_x, t0, lyap, cyc, mats, theta, theta_pow, n_req,
                  guard_mode, terms, out, work, cwork):
    """Evaluate the θ-D series at cycle k (arrays as :func:`pack_table`, :func:`make_buffers`),
    with ``t0`` (n, n) the Riccati term at the time-to-go (row k's, or between rows:
    :func:`t0_from_row`).

    The terms are evaluated at the state ``x``; the gain multiplies ``y`` (= x for a regulator,
    a consensus error for cooperative control): the shares of u are −R⁻¹B(x)ᵀ θⁱ Ti y.
    ``guard_mode``: 0 off, 1 compare Frobenius norms ‖θⁱ Ti‖_F, 2 compare the terms' shares of
    the command ‖R⁻¹Bᵀ θⁱ Ti y‖₂.
    Fills ``terms`` and ``out`` (θⁱ-scaled shares of u in columns 0…m−1, the θⁱ-scaled guard
    measure in column m). Returns (terms_used, guard_code). No allocation.
    """
    n, mdim = len(sizes[0]), len(sizes[1])
    a0 = mats[0]
    g0 = mats[1]
    r_inv = mats[2]
    g0r = mats[3]
    g0w = mats[4]
    rb = work[0]
    d_a = work[1]
    d_g = work[2]
    g1 = work[3]
    g2 = work[4]
    rhs = work[5]
    tmp = work[6]
    tx = work[7, 0]
    for i in range(mdim):                         # rb = R⁻¹ B(x)ᵀ
        for j in range(n):
            s = 0.0
            for l in range(mdim):
                s += r_inv[i, l] * b_x[j, l]
            rb[i, j] = s
    for i in range(out.shape[0]):
        for j in range(mdim + 1):
            out[i, j] = 0.0
    for i in range(n):
        for j in range(n):
            terms[0, i, j] = t0[i, j]
    c0 = _contribute(sizes, terms[0], 1.0, y, rb, tx, out[0, :mdim])
    out[0, mdim] = c0 if guard_mode == 2 else _fro(sizes, terms[0])
    used = 1
    code = GUARD_CODE_NONE
    if n_req > 1 and cyc[k, 0] == 0.0:
        code = GUARD_CODE_UNUSABLE
        n_req = 1
    has_dg = False
    if n_req > 1:
        for i in range(n):
            for j in range(n):
                d_a[i, j] = (a_x[i, j] - a0[i, j]) / theta
            for j in range(mdim):
                d_g[i, j] = (b_x[i, j] - g0[i, j]) / theta
                if d_g[i, j] != 0.0:
                    has_dg = True
        if has_dg:
            for i in range(n):                    # G1 = g0R⁻¹Δgᵀ + (·)ᵀ, G2 = ΔgR⁻¹Δgᵀ
                for j in range(n):
                    s1 = 0.0
                    for l in range(mdim):
                        s1 += g0r[i, l] * d_g[j, l]
                    tmp[i, j] = s1
            for i in range(n):
                for j in range(n):
                    g1[i, j] = tmp[i, j] + tmp[j, i]
                    s2 = 0.0
                    for l in range(mdim):
                        s3 = 0.0
                        for p in range(mdim):
                            s3 += d_g[i, p] * r_inv[p, l]
                        s2 += s3 * d_g[j, l]
                    g2[i, j] = s2
    v = lyap[k, 0]
    w = lyap[k, 1]
    mm = lyap[k, 2]
    for t in range(1, n_req):
        prev = terms[t - 1]
        _mm(sizes, prev, d_a, tmp)                # rhs = −(T(t−1) ΔA + ΔAᵀ T(t−1))
        for i in range(n):
            for j in range(n):
                rhs[i, j] = -(tmp[i, j] + tmp[j, i])
        for j in range(1, t):
            _add_mmm(sizes, terms[j], g0w, terms[t - j], tmp, rhs)
        if has_dg:
            for j in range(t):
                _add_mmm(sizes, terms[j], g1, terms[t - 1 - j], tmp, rhs)
            for j in range(t - 1):
                _add_mmm(sizes, terms[j], g2, terms[t - 2 - j], tmp, rhs)
        e = cyc[k, t]
        for i in range(n):
            for j in range(n):
                rhs[i, j] *= e
        _lyap_solve(sizes, v, w, mm, rhs, cwork[0], cwork[1], terms[t])
        ct = _contribute(sizes, terms[t], theta_pow[t], y, rb, tx, out[t, :mdim])
        out[t, mdim] = ct if guard_mode == 2 else theta_pow[t] * _fro(sizes, terms[t])
        if guard_mode != 0 and not (out[t, mdim] <= out[t - 1, mdim]):
            for i in range(mdim):
                out[t, i] = 0.0
            code = GUARD_CODE_TRUNCATED
            break
        used = t + 1
    last = out.shape[0] - 1                      # u = Σ of the used shares, in order
    for j in range(mdim):
        acc = out[0, j]
        for t in range(1, used):
            acc += out[t, j]
        out[last, j] = acc
    return used, code


@njit(cache=True, fastmath=False)
def _dre_slope(sizes, p, a0, g0w, q, out, tmp):
    """out = dT0/ds = −(P A0 + A0ᵀ P − P G0 P + Q) (the design's Riccati equation)."""
    n = len(sizes[0])
    for i in range(n):                          # tmp = G0 P
        for j in range(n):
            s = 0.0
            for l in range(n):
                s += g0w[i, l] * p[l, j]
            tmp[i, j] = s
    for i in range(n):
        for j in range(n):
            s = q[i, j]
            for l in range(n):
                s += p[i, l] * a0[l, j] + a0[l, i] * p[l, j] - p[i, l] * tmp[l, j]
            out[i, j] = -s


@njit(cache=True, fastmath=False)
def t0_from_row(sizes, p_row, ds, h_max, a0, g0w, q, out, work):
    """T0 a distance ``ds`` from a grid row where it is ``p_row``: classical RK4 on the Riccati
    equation in ceil(|ds| / h_max) equal substeps, as :func:`fsw.laws.thetad.t0_from_row`.
    ``work``: (6, n, n) scratch. No allocation."""
    n = len(sizes[0])
    steps = max(1, int(np.ceil(abs(ds) / h_max)))
    h = ds / steps
    k1, k2, k3, k4, stage, tmp = work[0], work[1], work[2], work[3], work[4], work[5]
    for i in range(n):
        for j in range(n):
            out[i, j] = p_row[i, j]
    for _ in range(steps):
        _dre_slope(sizes, out, a0, g0w, q, k1, tmp)
        for i in range(n):
            for j in range(n):
                stage[i, j] = out[i, j] + 0.5 * h * k1[i, j]
        _dre_slope(sizes, stage, a0, g0w, q, k2, tmp)
        for i in range(n):
            for j in range(n):
                stage[i, j] = out[i, j] + 0.5 * h * k2[i, j]
        _dre_slope(sizes, stage, a0, g0w, q, k3, tmp)
        for i in range(n):
            for j in range(n):
                stage[i, j] = out[i, j] + h * k3[i, j]
        _dre_slope(sizes, stage, a0, g0w, q, k4, tmp)
        for i in range(n):
            for j in range(n):
                out[i, j] = out[i, j] + (h / 6.0) * (k1[i, j] + 2.0 * k2[i, j] + 2.0 * k3[i, j]
                                                     + k4[i, j])


@njit(cache=True, fastmath=False)
def t0_at_grid(sizes, s_ns, t0_rows, dt_ns, h_max, a0, g0w, q, work):
    """T0 at grid position ``s_ns`` (grid units, 0 ≤ s_ns ≤ tf), as
    :meth:`fsw.laws.thetad.ThetaDLaw.t0_at`: the nearest row's (tf included) when on a grid
    point, else carried from it by :func:`t0_from_row` into ``work[6]`` (``work``: (7, n, n));
    the row and the distance: the rule :func:`fsw.laws.rules.t0_origin`."""
    row, rest = t0_origin_native(s_ns, dt_ns, t0_rows.shape[0] - 1)
    if rest == 0:
        return t0_rows[row]
    t0_from_row(sizes, t0_rows[row], rest * 1e-9, h_max, a0, g0w, q, work[6], work[:6])
    return work[6]


@njit(cache=True, fastmath=False)
def thetad_step_native(sizes, sdc, ctx, k, s_ns, x, y, t0_rows, dt_ns, h_max, a0, g0w, q, lyap,
                       cyc, mats, theta, theta_pow, n_req, guard_mode, terms, out, work, cwork,
                       a_x, b_x, t0_work):
    """The whole law step in one compiled call: T0 at the time-to-go (:func:`t0_at_grid`; row
    k's at s_ns = k·dt); B(x), and A(x) when a term beyond T0 is asked for, by the plant's
    compiled functions (:mod:`fsw.native.sdc`: ``sdc`` = their addresses [A, B], over the
    context ``ctx``) into the caller's buffers ``a_x`` (n, n), ``b_x`` (n, m); then
    :func:`thetad_series` (the series, the command).

    The plant's calls are here, not in a wrapper of the series: numba re-optimizes a callee's
    code in each compiled caller, so every layer costs a cold cache the series' compile again."""
    t0 = t0_at_grid(sizes, s_ns, t0_rows, dt_ns, h_max, a0, g0w, q, t0_work)
    call_sdc(sdc[1], x, ctx, b_x)
    if n_req > 1:
        call_sdc(sdc[0], x, ctx, a_x)
    return thetad_series(sizes, k, x, y, a_x, b_x, t0, lyap, cyc, mats, theta, theta_pow, n_req,
                         guard_mode, terms, out, work, cwork)


def block_layout(n: int, m: int, n_terms: int) -> tuple[tuple[str, tuple[int, ...]], ...]:
    """The order and shapes of the law's small arrays in one float64 block (:func:`pack_block`),
    for ``n`` states, ``m`` controls and ``n_terms`` terms: first the n × n matrices (the
    fixed ones, then the step's buffers), then ``head`` = [h_max, θ], the θ powers, the output
    block and B(x). A compiled caller takes the block as one argument and views its parts
    (:func:`block_views`): numba's dispatcher converts each array argument at every call, and
    these are a dozen; the n × n parts are one (K, n, n) stack, so that their views are
    indexing, not reshapes (a reshape calls a helper)."""
    return (("a0", (n, n)), ("g0w", (n, n)), ("q", (n, n)), ("mats", (5, n, n)),
            ("terms", (n_terms, n, n)), ("work", (8, n, n)), ("a_x", (n, n)),
            ("t0_work", (7, n, n)), ("head", (2,)), ("theta_pow", (n_terms,)),
            ("out", (n_terms + 1, m + 1)), ("b_x", (n, m)))


#: how many n × n matrices lead the block, beyond the n_terms of ``terms``
_SQUARES = 3 + 5 + 8 + 1 + 7


def pack_block(n: int, m: int, n_terms: int, arrays: dict[str, np.ndarray]
               ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The block of :func:`block_layout` holding ``arrays`` (by name, copied in), and its
    parts as views: the caller keeps the views as its arrays, so that what a compiled call
    writes into the block is what the caller reads."""
    layout = block_layout(n, m, n_terms)
    block = np.zeros(sum(int(np.prod(shape)) for _, shape in layout))
    views, at = {}, 0
    for name, shape in layout:
        size = int(np.prod(shape))
        views[name] = block[at:at + size].reshape(shape)
        views[name][...] = arrays[name]
        at += size
    return block, views


@njit(cache=True, fastmath=False)
def block_views(block, n, m, n_t):
    """The parts of a :func:`pack_block` block, in :func:`block_layout`'s order (the same
    offsets: tests/test_compiled_tick.py): the n × n stack by one reshape and indexing, the
    rest by slices and two reshapes."""
    k = _SQUARES + n_t
    squares = block[:k * n * n].reshape((k, n, n))
    a0, g0w, q = squares[0], squares[1], squares[2]
    mats = squares[3:8]
    terms = squares[8:8 + n_t]
    work = squares[8 + n_t:16 + n_t]
    a_x = squares[16 + n_t]
    t0_work = squares[17 + n_t:24 + n_t]
    at = k * n * n
    head = block[at:at + 2]
    at += 2
    theta_pow = block[at:at + n_t]
    at += n_t
    out = block[at:at + (n_t + 1) * (m + 1)].reshape((n_t + 1, m + 1))
    at += (n_t + 1) * (m + 1)
    b_x = block[at:at + n * m].reshape((n, m))
    return a0, g0w, q, mats, terms, work, a_x, t0_work, head, theta_pow, out, b_x

"""The Lyapunov operator L(T) = T Acl + Aclᵀ T, factorized offline, applied online.

With the eigendecomposition Acl = V Λ V⁻¹ (W = V⁻¹), multiplying L(T) = C on the left by Vᵀ and on
the right by V gives T̃ Λ + Λ T̃ = Vᵀ C V with T̃ = Vᵀ T V, so

    T = Wᵀ [ (Vᵀ C V) ∘ M ] W,   M_ij = 1 / (λ_i + λ_j).

Storing V, W and M is O(n²) per cycle (the seed's Kronecker inverse is O(n⁴)); the online solve is
four small complex matrix products and one elementwise product, with no inverse and no
factorization.

The discrete law's Stein operator S(P) = P − Φclᵀ P Φcl factorizes the same way (Φcl = V Λ W):
Vᵀ S(P) V = P̃ − Λ P̃ Λ, so P = Wᵀ[(Vᵀ C V) ∘ M]W with M_ij = 1/(1 − λ_i λ_j): the same stored
V, W, M and the same online solve.

Conditioning is measured at design time:

* ``cond``: the 2-norm condition number of the n²×n² Kronecker form I⊗Aclᵀ + Aclᵀ⊗I, i.e. of the
  operator itself (infinite when some λ_i + λ_j = 0);
* ``kappa_v``: the condition number of V, which bounds the extra rounding of the eigen route
  (a near-defective Acl makes it large even when the operator is well-posed).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LyapunovFactor:
    """Offline factorization of L(T) = T Acl + Aclᵀ T for one cycle.

    Attributes
    ----------
    v, w : (n, n) complex arrays
        Eigenvectors of Acl and their inverse.
    m : (n, n) complex array
        1 / (λ_i + λ_j); zero where the operator is singular.
    cond : float
        2-norm condition number of the operator (inf when singular).
    kappa_v : float
        Condition number of V.
    """

    v: np.ndarray
    w: np.ndarray
    m: np.ndarray
    cond: float
    kappa_v: float


def kronecker_form(a_cl: np.ndarray, operator: str = "lyapunov") -> np.ndarray:
    """The n²×n² matrix K with vec(L(T)) = K vec(T) (column-major vec); ``a_cl`` may be a stack
    (..., n, n), giving (..., n², n²). ``operator``: "lyapunov", L(T) = T Acl + Aclᵀ T, or
    "stein", L(P) = P − Φclᵀ P Φcl (``a_cl`` = Φcl, the discrete law's)."""
    # entry (i, k), (j, l) of the (..., n, n, n, n) form is row i·n + k, column j·n + l; every
    # term is 0.0 + a product (a −0.0 entry of Aᵀ enters as +0.0), the values the einsum
    # "...ij,...kl->...ikjl" gave before, to the bit, in a quarter of its time for n = 6
    a_t = np.swapaxes(np.asarray(a_cl, dtype=float), -1, -2) + 0.0
    n, stack = a_t.shape[-1], a_t.shape[:-2]
    if operator == "stein":                         # I − Φclᵀ⊗Φclᵀ
        kron = a_t[..., :, None, :, None] * a_t[..., None, :, None, :] + 0.0
        return np.eye(n * n) - kron.reshape(*stack, n * n, n * n)
    # I⊗Aᵀ + Aᵀ⊗I: Aᵀ on the diagonal blocks (i = j), then Aᵀ's entry (i, j) added on the
    # diagonal (k = l) of block (i, j); the products with 0 or 1 are exact
    form = np.zeros((*stack, n, n, n, n))
    for i in range(n):
        form[..., i, :, i, :] = a_t
    for k in range(n):
        form[..., :, k, :, k] += a_t
    return form.reshape(*stack, n * n, n * n)


def factorize(a_cl: np.ndarray) -> LyapunovFactor:
    """Factorize the Lyapunov operator of one closed-loop matrix Acl (n, n)."""
    v, w, m, cond, kappa = factorize_stack(np.asarray(a_cl, dtype=float)[None])
    return LyapunovFactor(v=v[0], w=w[0], m=m[0], cond=float(cond[0]), kappa_v=float(kappa[0]))


def factorize_stack(a_cl: np.ndarray, chunk: int = 256, workers: int | None = None,
                    operator: str = "lyapunov"
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Factorize the Lyapunov operators of a stack of closed-loop matrices (K, n, n) at once
    (batched LAPACK calls, ``chunk`` rows at a time to bound memory: the Kronecker forms are
    n⁴ each; the chunks on ``workers`` threads, default one per core: LAPACK releases the GIL,
    and every row's arithmetic is the same whichever thread does it). Returns V, W, M (K, n, n)
    complex, cond and κ(V) (K,), as :func:`factorize` per row; rows with a singular V get
    W = M = 0. Design is offline: the flight process never calls this.

    ``operator = "stein"`` factorizes P − Φclᵀ P Φcl instead (``a_cl`` holding Φcl): the same
    V and W, M_ij = 1 / (1 − λ_i λ_j), and the condition number of I − Φclᵀ⊗Φclᵀ; the online
    solve (:func:`solve`) is the same."""
    a_cl = np.asarray(a_cl, dtype=float)
    k, n = a_cl.shape[0], a_cl.shape[-1]
    vwm = np.zeros((k, 3, n, n), dtype=complex)     # V, W, M adjacent (the table's layout)
    v, w, m = vwm[:, 0], vwm[:, 1], vwm[:, 2]
    cond = np.zeros(k)
    kappa = np.zeros(k)
    spans = [(lo, min(k, lo + chunk)) for lo in range(0, k, chunk)]
    workers = workers or min(len(spans), os.cpu_count() or 1)
    if workers > 1:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(workers) as pool:
            list(pool.map(lambda span: _factorize_chunk(a_cl, *span, v, w, m, cond, kappa,
                                                        operator), spans))
    else:
        for lo, hi in spans:
            _factorize_chunk(a_cl, lo, hi, v, w, m, cond, kappa, operator)
    return v, w, m, cond, kappa


def _factorize_chunk(a_cl, lo, hi, v, w, m, cond, kappa, operator="lyapunov") -> None:
    """Rows lo … hi − 1 of :func:`factorize_stack`, written into its arrays."""
    lam, vec = np.linalg.eig(a_cl[lo:hi])
    # a batch is complex as soon as one row is; rows with real eigenvalues are taken back
    # to real arithmetic, so every row gets the bits (signed zeros too) of a lone call
    real = np.all(lam.imag == 0.0, axis=1) if np.iscomplexobj(lam) else np.ones(hi - lo, bool)
    vec = np.where(real[:, None, None], vec.real, vec).astype(complex)
    v[lo:hi] = vec
    kappa[lo:hi] = np.linalg.cond(vec)
    sv = np.linalg.svd(kronecker_form(a_cl[lo:hi], operator), compute_uv=False)
    with np.errstate(divide="ignore", invalid="ignore"):
        cond[lo:hi] = np.where(sv[:, -1] > 0.0, sv[:, 0] / sv[:, -1], np.inf)
        ok = np.isfinite(kappa[lo:hi])
        if np.any(ok):
            rows = np.flatnonzero(ok) + lo
            w[rows] = np.linalg.inv(v[rows])
        for kind in (True, False):        # real rows in real arithmetic, as one at a time
            sel = ok & (real == kind)
            if np.any(sel):
                lam_s = lam[sel].real if kind else lam[sel]
                if operator == "stein":             # P̃ − Λ P̃ Λ = Vᵀ C V
                    sums = 1.0 - lam_s[:, :, None] * lam_s[:, None, :]
                else:                               # T̃ Λ + Λ T̃ = Vᵀ C V
                    sums = lam_s[:, :, None] + lam_s[:, None, :]
                m[np.flatnonzero(sel) + lo] = np.where(sums != 0.0, 1.0 / sums, 0.0)


def solve(v: np.ndarray, w: np.ndarray, m: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Solve T Acl + Aclᵀ T = C with a precomputed factor (pure numpy reference path).

    Parameters
    ----------
    v, w, m : (n, n) complex arrays
        From :func:`factorize`.
    c : (n, n) real array
        Right-hand side (symmetric for the θ-D recursion).

    Returns
    -------
    (n, n) real array
        T (the imaginary part, pure rounding for a real Acl, is discarded).
    """
    c_tilde = v.T @ c @ v
    return (w.T @ (c_tilde * m) @ w).real

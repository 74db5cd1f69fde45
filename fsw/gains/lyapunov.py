"""The Lyapunov operator L(T) = T Acl + Aclᵀ T, factorized offline, applied online.

With the eigendecomposition Acl = V Λ V⁻¹ (W = V⁻¹), multiplying L(T) = C on the left by Vᵀ and on
the right by V gives T̃ Λ + Λ T̃ = Vᵀ C V with T̃ = Vᵀ T V, so

    T = Wᵀ [ (Vᵀ C V) ∘ M ] W,   M_ij = 1 / (λ_i + λ_j).

Storing V, W and M is O(n²) per cycle (the seed's Kronecker inverse is O(n⁴)); the online solve is
four small complex matrix products and one elementwise product, with no inverse and no
factorization.

Conditioning is measured at design time:

* ``cond``: the 2-norm condition number of the n²×n² Kronecker form I⊗Aclᵀ + Aclᵀ⊗I, i.e. of the
  operator itself (infinite when some λ_i + λ_j = 0);
* ``kappa_v``: the condition number of V, which bounds the extra rounding of the eigen route
  (a near-defective Acl makes it large even when the operator is well-posed).
"""

from __future__ import annotations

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


def kronecker_form(a_cl: np.ndarray) -> np.ndarray:
    """The n²×n² matrix K with vec(T Acl + Aclᵀ T) = K vec(T) (column-major vec)."""
    n = a_cl.shape[0]
    eye = np.eye(n)
    return np.kron(eye, a_cl.T) + np.kron(a_cl.T, eye)


def factorize(a_cl: np.ndarray) -> LyapunovFactor:
    """Factorize the Lyapunov operator of one closed-loop matrix Acl (n, n)."""
    lam, v = np.linalg.eig(a_cl)
    v = v.astype(complex)
    kappa_v = float(np.linalg.cond(v))
    sums = lam[:, None] + lam[None, :]
    sv = np.linalg.svd(kronecker_form(a_cl), compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0.0 else float("inf")
    if not np.isfinite(kappa_v):
        w = np.zeros_like(v)
        m = np.zeros_like(sums)
    else:
        w = np.linalg.inv(v)
        with np.errstate(divide="ignore", invalid="ignore"):
            m = np.where(sums != 0.0, 1.0 / sums, 0.0)
    return LyapunovFactor(v=v, w=w, m=m.astype(complex), cond=cond, kappa_v=kappa_v)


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

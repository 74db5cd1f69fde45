"""Finite-horizon discrete Riccati solutions for the sampled plant x⁺ = Φ x + Γ u with the
sampled cost ½ Σ (xᵀ Q_d x + 2 xᵀ M_d u + uᵀ R_d u) + ½ x_Nᵀ S_f x_N (:mod:`fsw.gains.sampling`).

* :func:`riccati_step` / :func:`backward_recursion`: P_N = S_f and, backward,

      S_k = R_d + Γᵀ P_{k+1} Γ,     K_k = S_k⁻¹ (Γᵀ P_{k+1} Φ + M_dᵀ),
      P_k = Φᵀ P_{k+1} Φ + Q_d − (Φᵀ P_{k+1} Γ + M_d) K_k,          u_k = −K_k x_k,

  exact finite-horizon discrete LQ (the discrete θ-D's T0, the design's offline work).
* :func:`frozen_discrete_riccati`: the same recursion for constant matrices after j steps, in
  closed form (the discrete FSDRE's per-cycle solve). With the cross term removed
  (Φ̄ = Φ − Γ R_d⁻¹ M_dᵀ, Q̄ = Q_d − M_d R_d⁻¹ M_dᵀ, G = Γ R_d⁻¹ Γᵀ), P+ the stabilizing DARE
  solution, Φcl = (I + G P+)⁻¹ Φ̄, Ĝ = (I + G P+)⁻¹ G and D the Stein solution of
  D − Φcl D Φclᵀ = Ĝ:

      P_j = P+ + (Φclʲ)ᵀ Δ (I + G_j Δ)⁻¹ Φclʲ,   Δ = S_f − P+,   G_j = D − Φclʲ D (Φclʲ)ᵀ,

  the discrete twin of the continuous inverse-free form (docs/method.md), checked against the
  recursion in tests/test_discrete.py.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from fsw.errors import DesignError


def riccati_step(p_next: np.ndarray, phi: np.ndarray, gamma: np.ndarray, q_d: np.ndarray,
                 m_d: np.ndarray, r_d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(P_k, K_k) from P_{k+1}: one step of the backward recursion (module docstring)."""
    pg = p_next @ gamma
    s = r_d + gamma.T @ pg
    k = np.linalg.solve(s, pg.T @ phi + m_d.T)
    p = phi.T @ p_next @ phi + q_d - (phi.T @ pg + m_d) @ k
    return 0.5 * (p + p.T), k


def backward_recursion(phi: np.ndarray, gamma: np.ndarray, q_d: np.ndarray, m_d: np.ndarray,
                       r_d: np.ndarray, s_f: np.ndarray, steps: int) -> np.ndarray:
    """P_0 … P_N (N = ``steps``) of the recursion from P_N = S_f, shape (N + 1, n, n), for
    constant matrices (n, n) … or one set per step: stacks (N, n, n) ….

    Raises
    ------
    DesignError
        When a step's S_k is singular or P is not finite.
    """
    per_row = phi.ndim == 3
    n = phi.shape[-1]
    out = np.zeros((steps + 1, n, n))
    out[steps] = 0.5 * (s_f + s_f.T)
    for k in range(steps - 1, -1, -1):
        mats = (phi[k], gamma[k], q_d[k], m_d[k], r_d[k]) if per_row else \
            (phi, gamma, q_d, m_d, r_d)
        try:
            out[k], _ = riccati_step(out[k + 1], *mats)
        except np.linalg.LinAlgError as exc:
            raise DesignError(f"discrete Riccati recursion: R_d + ΓᵀPΓ singular at step {k}") \
                from exc
        if not np.all(np.isfinite(out[k])):
            raise DesignError(f"discrete Riccati recursion: P not finite at step {k}")
    return out


def frozen_discrete_riccati(phi: np.ndarray, gamma: np.ndarray, q_d: np.ndarray,
                            m_d: np.ndarray, r_d: np.ndarray, s_f: np.ndarray,
                            steps: int) -> np.ndarray:
    """P after ``steps`` backward steps from S_f for constant matrices, closed form (module
    docstring). Raises ``np.linalg.LinAlgError`` or ``ValueError`` when the frozen pair has no
    stabilizing DARE solution (the caller holds its last command)."""
    r_inv_mt = np.linalg.solve(r_d, m_d.T)
    phi_bar = phi - gamma @ r_inv_mt
    q_bar = q_d - m_d @ r_inv_mt
    q_bar = 0.5 * (q_bar + q_bar.T)
    p_plus = sla.solve_discrete_are(phi_bar, gamma, q_bar, r_d)
    if steps == 0:
        return 0.5 * (s_f + s_f.T)
    n = phi.shape[0]
    g = gamma @ np.linalg.solve(r_d, gamma.T)
    lift = np.eye(n) + g @ p_plus
    phi_cl = np.linalg.solve(lift, phi_bar)
    g_hat = np.linalg.solve(lift, g)
    g_hat = 0.5 * (g_hat + g_hat.T)
    d = sla.solve_discrete_lyapunov(phi_cl, g_hat)
    power = np.linalg.matrix_power(phi_cl, int(steps))
    g_j = d - power @ d @ power.T
    delta = s_f - p_plus
    p = p_plus + power.T @ delta @ np.linalg.solve(np.eye(n) + g_j @ delta, power)
    return 0.5 * (p + p.T)

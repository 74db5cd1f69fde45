"""Finite-horizon Riccati solutions.

* :func:`integrate_backward_dre`: T0(t) on a time grid from the differential Riccati equation
  −Ṫ0 = T0 A0 + A0ᵀ T0 − T0 G0 T0 + Q, T0(tf) = S_f (seed eq. 2.19), integrated backward offline.
* :func:`frozen_finite_horizon_riccati`: the exact solution of the same equation for a constant
  (A, B) at time-to-go τ, in the inverse-free form of Heydari & Balakrishnan (docs/method.md):
  P(τ) = P+ + Φᵀ Δf (I + G Δf)⁻¹ Φ. It is the FSDRE law's per-cycle solve, and the closed form
  that validates the integrator for linear plants.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
from scipy.integrate import solve_ivp

from fsw.errors import DesignError

#: Relative and absolute tolerances of the DOP853 backward integration (absolute scaled by the
#: size of the data). Validated to ~1e-10 relative against the closed form (tests/test_riccati.py).
DRE_RTOL = 1e-12
DRE_ATOL_REL = 1e-13
#: Right-hand-side evaluations after which the integration is refused as too stiff (a normal
#: design of the shipped scenarios takes ~1e3–1e5).
DRE_MAX_EVALS = 2_000_000


def integrate_backward_dre(a0: np.ndarray, g0_weight: np.ndarray, q: np.ndarray, s_f: np.ndarray,
                           t_grid_s: np.ndarray) -> np.ndarray:
    """Integrate the differential Riccati equation backward from tf = t_grid_s[-1].

    Parameters
    ----------
    a0 : (n, n) array
        Constant drift matrix A0.
    g0_weight : (n, n) array
        G0 = g0 R⁻¹ g0ᵀ.
    q, s_f : (n, n) arrays
        State weight and terminal weight (T0(tf) = S_f).
    t_grid_s : (N + 1,) array
        Increasing grid times in seconds; the last one is tf.

    Returns
    -------
    (N + 1, n, n) array
        T0 at each grid time, symmetrized.

    Raises
    ------
    DesignError
        When the integration fails or the solution is not finite.
    """
    n = a0.shape[0]
    scale = max(1.0, float(np.max(np.abs(s_f))), float(np.max(np.abs(q))))

    evals = [0]

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        evals[0] += 1
        t0 = y.reshape(n, n)
        with np.errstate(over="ignore", invalid="ignore"):      # checked just below
            out = -(t0 @ a0 + a0.T @ t0 - t0 @ g0_weight @ t0 + q).ravel()
        if not np.all(np.isfinite(out)):
            raise DesignError(f"Riccati solution T0 is not finite at t = {t:.6g} s (the right-hand "
                              f"side overflowed: are Q and S_f of a sensible size? max |S_f| = "
                              f"{np.max(np.abs(s_f)):.3g}, max |Q| = {np.max(np.abs(q)):.3g})")
        if evals[0] > DRE_MAX_EVALS:
            raise DesignError(f"backward Riccati integration: more than {DRE_MAX_EVALS} "
                              f"evaluations, stuck at t = {t:.6g} s (the equation is too stiff "
                              f"there: max |S_f| = {np.max(np.abs(s_f)):.3g}, max |Q| = "
                              f"{np.max(np.abs(q)):.3g}, max |G0| = "
                              f"{np.max(np.abs(g0_weight)):.3g})")
        return out

    t_f = float(t_grid_s[-1])
    t_start = float(t_grid_s[0])
    if t_f == t_start:
        return s_f[None, :, :].copy()
    sol = solve_ivp(rhs, (t_f, t_start), s_f.ravel(), method="DOP853", rtol=DRE_RTOL,
                    atol=DRE_ATOL_REL * scale, t_eval=t_grid_s[::-1])
    if not sol.success:
        raise DesignError(f"backward Riccati integration failed: {sol.message}")
    out = sol.y.T[::-1].reshape(-1, n, n)
    if not np.all(np.isfinite(out)):
        bad = int(np.argmax(~np.all(np.isfinite(out.reshape(len(out), -1)), axis=1)))
        raise DesignError(f"Riccati solution T0 is not finite at grid index {bad} "
                          f"(t = {t_grid_s[bad]:.6g} s)")
    out = out + out.transpose(0, 2, 1)      # symmetrized: 0.5 (T0 + T0ᵀ), one temporary
    out *= 0.5
    out[-1] = s_f
    return out


def frozen_finite_horizon_riccati(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray,
                                  s_f: np.ndarray, tau_s: float) -> np.ndarray:
    """Exact finite-horizon Riccati matrix of the frozen linear system (A, B) at time-to-go τ.

    P+ is the stabilizing ARE solution, Acl = A − S P+ with S = B R⁻¹ Bᵀ, D solves
    Acl D + D Aclᵀ = S, Φ = e^{Acl τ}, Δf = S_f − P+, G = Φ D Φᵀ − D, and
    P = P+ + Φᵀ Δf (I + G Δf)⁻¹ Φ. Valid for singular Δf and zero entries of S_f.

    Parameters
    ----------
    a : (n, n), b : (n, m), q : (n, n), r : (m, m), s_f : (n, n) arrays
    tau_s : float
        Time to go tf − t, seconds (≥ 0).

    Returns
    -------
    (n, n) array
        Symmetric P(τ).

    Raises
    ------
    numpy.linalg.LinAlgError, ValueError
        From scipy when the frozen pair is not stabilizable (no stabilizing ARE solution).
    """
    p_plus = sla.solve_continuous_are(a, b, q, r)
    s = b @ np.linalg.solve(r, b.T)
    a_cl = a - s @ p_plus
    d = sla.solve_continuous_lyapunov(a_cl, s)
    phi = sla.expm(a_cl * tau_s)
    delta_f = s_f - p_plus
    g = phi @ d @ phi.T - d
    n = a.shape[0]
    p = p_plus + phi.T @ delta_f @ np.linalg.solve(np.eye(n) + g @ delta_f, phi)
    return 0.5 * (p + p.T)

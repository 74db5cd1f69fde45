"""T0 from the backward DRE, and the frozen finite-horizon solution used by FSDRE."""

import numpy as np
import scipy.linalg as sla
from scipy.integrate import solve_ivp

from fsw.gains.riccati import frozen_finite_horizon_riccati, integrate_backward_dre


def _dre_reference(a, b, q, r, s_f, tau):
    """Independent backward integration of the DRE (DOP853, tight tolerances)."""
    n = a.shape[0]
    s = b @ np.linalg.solve(r, b.T)

    def rhs(_t, y):
        p = y.reshape(n, n)
        return (p @ a + a.T @ p - p @ s @ p + q).ravel()   # dP/dτ in time-to-go

    sol = solve_ivp(rhs, (0.0, tau), s_f.ravel(), method="DOP853", rtol=1e-12, atol=1e-13)
    return sol.y[:, -1].reshape(n, n)


def test_t0_matches_closed_form_for_a_linear_plant(rng):
    n, m = 3, 2
    a0 = rng.standard_normal((n, n))
    g0 = rng.standard_normal((n, m))
    q = np.diag([1.0, 0.5, 2.0])
    r = np.diag([1.0, 3.0])
    s_f = np.diag([4.0, 0.0, 1.0])
    grid = np.linspace(0.0, 3.0, 61)
    t0 = integrate_backward_dre(a0, g0 @ np.linalg.solve(r, g0.T), q, s_f, grid)
    for k in (0, 10, 30, 59, 60):
        closed = frozen_finite_horizon_riccati(a0, g0, q, r, s_f, grid[-1] - grid[k])
        assert np.linalg.norm(t0[k] - closed) <= 1e-9 * np.linalg.norm(closed)


def test_frozen_solution_matches_integrated_dre(rng):
    a = np.array([[0.0, 1.0], [2.0, -0.5]])
    b = np.array([[0.0], [1.0]])
    q = np.eye(2)
    r = np.array([[0.5]])
    p_plus = sla.solve_continuous_are(a, b, q, r)
    cases = {
        "diagonal S_f": np.diag([5.0, 5.0]),
        "S_f with zero entries": np.diag([0.0, 1e3]),
        "S_f = 0": np.zeros((2, 2)),
        "S_f - P+ singular (zero)": p_plus.copy(),
        "S_f - P+ rank one": p_plus + 3.0 * np.outer([1.0, 2.0], [1.0, 2.0]),
    }
    for label, s_f in cases.items():
        for tau in (0.0, 0.3, 2.0, 15.0):
            ours = frozen_finite_horizon_riccati(a, b, q, r, s_f, tau)
            ref = _dre_reference(a, b, q, r, s_f, tau) if tau > 0 else s_f
            scale = max(1.0, np.linalg.norm(ref))
            assert np.linalg.norm(ours - ref) <= 1e-9 * scale, (label, tau)


def test_textbook_form_breaks_where_ours_does_not():
    """Why the inverse-free form: the textbook P+ + [e^{−Acl τ}((S_f − P+)⁻¹ − D)e^{−Aclᵀ τ} + D]⁻¹
    needs (S_f − P+)⁻¹, which does not exist when S_f − P+ is singular."""
    a = np.array([[0.0, 1.0], [2.0, -0.5]])
    b = np.array([[0.0], [1.0]])
    q, r = np.eye(2), np.array([[0.5]])
    p_plus = sla.solve_continuous_are(a, b, q, r)
    s_f = p_plus + 3.0 * np.outer([1.0, 2.0], [1.0, 2.0])     # S_f − P+ has rank one
    assert np.linalg.cond(s_f - p_plus) > 1e12                 # numerically singular
    ours = frozen_finite_horizon_riccati(a, b, q, r, s_f, 1.0)
    ref = _dre_reference(a, b, q, r, s_f, 1.0)
    assert np.linalg.norm(ours - ref) <= 1e-9 * np.linalg.norm(ref)

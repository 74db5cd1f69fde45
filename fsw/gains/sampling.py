"""Exact zero-order-hold sampling of a linear plant and of the continuous cost over one sample.

For ẋ = A x + B u with u held constant over [0, h] (h in the schedule's unit: s, or the RLV's
ft), and the running cost ½ ∫ (xᵀ Q x + uᵀ R u) over the sample:

    x(h) = Φ x(0) + Γ u,                Φ = e^{A h},  Γ = ∫₀ʰ e^{A s} ds B,
    ½ ∫₀ʰ (…) = ½ [x(0)ᵀ Q_d x(0) + 2 x(0)ᵀ M_d u + uᵀ R_d u],

    [Q_d  M_d ]   ∫₀ʰ                 [Q 0]
    [M_dᵀ R_d ] =     e^{Fᵀ s} W e^{F s} ds,   F = [A B; 0 0],  W = [0 R] (block diagonal),

the cross term M_d included. Both come from one matrix exponential each (Van Loan 1978): e^{F h}
gives Φ and Γ; e^{[−Fᵀ W; 0 F] h} = [E11 E12; 0 E22] gives the integral as E22ᵀ E12 (E22 = e^{F h}).
Design-time code (scipy); the flight process calls only the compiled twins where it needs them.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla


def zoh(a: np.ndarray, b: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(Φ, Γ) of the plant (A, B) sampled with a zero-order hold over h."""
    n, m = b.shape
    f = np.zeros((n + m, n + m))
    f[:n, :n], f[:n, n:] = a, b
    e = sla.expm(f * h)
    return e[:n, :n], e[:n, n:]


def held_state(a: np.ndarray, b: np.ndarray, x: np.ndarray, u: np.ndarray, h: float
               ) -> np.ndarray:
    """Φ x + Γ u: the state of ẋ = A x + B u after h from x with u held (:func:`zoh`)."""
    phi, gamma = zoh(a, b, h)
    return phi @ x + gamma @ u


def sampled_cost(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray,
                 h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Q_d, M_d, R_d): the continuous running cost integrated over one held sample (module
    docstring); symmetric parts symmetrized."""
    n, m = b.shape
    f = np.zeros((n + m, n + m))
    f[:n, :n], f[:n, n:] = a, b
    w = np.zeros((n + m, n + m))
    w[:n, :n], w[n:, n:] = q, r
    big = np.zeros((2 * (n + m), 2 * (n + m)))
    big[: n + m, : n + m] = -f.T
    big[: n + m, n + m:] = w
    big[n + m:, n + m:] = f
    e = sla.expm(big * h)
    integral = e[n + m:, n + m:].T @ e[: n + m, n + m:]
    integral = 0.5 * (integral + integral.T)
    return integral[:n, :n], integral[:n, n:], integral[n:, n:]


def sample(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray, h: float
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(Φ, Γ, Q_d, M_d, R_d) of the plant and cost over one held sample of length h."""
    phi, gamma = zoh(a, b, h)
    return (phi, gamma, *sampled_cost(a, b, q, r, h))

"""The sampled split the discrete design works on, one set of matrices per update interval.

* :func:`constant_rows`: the constant split (A0, g0) sampled exactly over h (the same every row).
* :func:`reference_rows`: for a plant with a time-varying reference model
  (:meth:`fsw.plant.ReferenceModel.reference_context`): over each interval [t_k, t_k + h] the model
  linearized on its reference, ė = A(t) e + B(t) u, is integrated with its context predicted
  ahead (the J2 chief's Xu–Wang parameters), by classical RK4 in ``substeps`` steps, together
  with everything the design needs:

      Φ' = A Φ,  Γ' = A Γ + B                      (Φ(t_k) = I, Γ(t_k) = 0: the transition and
                                                    the held input's matrix over the interval)
      Q_d' = Φᵀ Q Φ,  M_d' = Φᵀ Q Γ,  R_d' = R + Γᵀ Q Γ   (the continuous cost with u held)
      d' = A d + B (u_ff(t) − u_ff(t_k))            (what holding u_ff(t_k) misses of the
                                                    feed-forward over the interval)

  and the feed-forward correction Δu_ff,k = Γ_k⁺ d_k (least squares): held together with the
  online u_ff(t_k) it gives the state the varying feed-forward would, at t_{k+1}.

Both return a dict of stacks: ``phi0`` (N, n, n), ``gamma0`` (N, n, m), ``q_d`` (N, n, n),
``m_d`` (N, n, m), ``r_d`` (N, m, m), ``du_ff`` (N, m). Offline code.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from fsw.gains.sampling import sample
from fsw.rk4 import rk4_step

#: RK4 steps per update interval in :func:`reference_rows` (J2: 12.5 s steps at 100 s updates,
#: a relative error per step of ~(ω h)⁵ ≈ 1e-10 for the orbital rate ω)
SUBSTEPS = 8


def constant_rows(a0: np.ndarray, g0: np.ndarray, q: np.ndarray, r: np.ndarray, h: float,
                  cycles: int) -> dict[str, np.ndarray]:
    """The constant split sampled over h, repeated for each of ``cycles`` rows."""
    phi, gamma, q_d, m_d, r_d = sample(a0, g0, q, r, h)
    rows = {"phi0": phi, "gamma0": gamma, "q_d": q_d, "m_d": m_d, "r_d": r_d,
            "du_ff": np.zeros(g0.shape[1])}
    return {k: np.repeat(v[None], cycles, axis=0) for k, v in rows.items()}


def reference_rows(dynamics: Callable, z0: np.ndarray, q: np.ndarray, r: np.ndarray,
                   h: float, cycles: int, substeps: int = SUBSTEPS) -> dict[str, np.ndarray]:
    """The time-varying reference model sampled over each interval (module docstring).
    ``dynamics(t, z) -> (A, B, u_ff, ż)``; ``z0`` the context at t = 0."""
    a, b, _, _ = dynamics(0.0, z0)
    n, m = b.shape
    out = {"phi0": np.zeros((cycles, n, n)), "gamma0": np.zeros((cycles, n, m)),
           "q_d": np.zeros((cycles, n, n)), "m_d": np.zeros((cycles, n, m)),
           "r_d": np.zeros((cycles, m, m)), "du_ff": np.zeros((cycles, m))}
    z = np.asarray(z0, dtype=float).copy()
    step = h / substeps
    for k in range(cycles):
        t_k = k * h
        u_ff_k = dynamics(t_k, z)[2]
        y = _pack(np.eye(n), np.zeros((n, m)), np.zeros((n, n)), np.zeros((n, m)),
                  np.zeros((m, m)), np.zeros(n), z)

        def rate(t, y_):
            phi, gam, _, _, _, d, zz = _unpack(y_, n, m)
            a_t, b_t, u_ff, z_dot = dynamics(t, zz)
            return _pack(a_t @ phi, a_t @ gam + b_t, phi.T @ q @ phi, phi.T @ q @ gam,
                         r + gam.T @ q @ gam, a_t @ d + b_t @ (u_ff - u_ff_k), z_dot)

        for i in range(substeps):
            y = rk4_step(rate, t_k + i * step, y, step)
        phi, gam, q_d, m_d, r_d, d, z = _unpack(y, n, m)
        out["phi0"][k], out["gamma0"][k] = phi, gam
        out["q_d"][k], out["m_d"][k], out["r_d"][k] = 0.5 * (q_d + q_d.T), m_d, 0.5 * (r_d + r_d.T)
        out["du_ff"][k] = np.linalg.lstsq(gam, d, rcond=None)[0]
    return out


def _pack(*parts: np.ndarray) -> np.ndarray:
    return np.concatenate([np.ravel(p) for p in parts])


def _unpack(y: np.ndarray, n: int, m: int) -> tuple[np.ndarray, ...]:
    sizes = [(n, n), (n, m), (n, n), (n, m), (m, m), (n,)]
    out, i = [], 0
    for shape in sizes:
        size = int(np.prod(shape))
        out.append(y[i:i + size].reshape(shape))
        i += size
    out.append(y[i:])
    return tuple(out)

"""How well a run's estimator did: its error against the truth, and its consistency.

The error at cycle k is x̂⁺_k − x(t_k), x the truth's noise-free measurement of the flight-model
state (what a perfect sensor would have delivered). Consistency is the normalized estimation
error squared, NEES_k = e_kᵀ P_k⁻¹ e_k: for a consistent filter its mean over N cycles lies in
the two-sided 95 % band of χ²(N·n)/N (the cycles' errors taken as independent, the usual test).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy import stats


def _nees(error: np.ndarray, P: np.ndarray) -> float:
    """eᵀP⁻¹e, NaN where P is singular (no consistency to judge)."""
    try:
        return float(error @ np.linalg.solve(P, error))
    except np.linalg.LinAlgError:
        return float("nan")


def estimation_summary(name: str, estimates: Sequence, truth: np.ndarray,
                       state_names: Sequence[str], disturbance_names: Sequence[str] = ()
                       ) -> dict:
    """The ``estimation`` summary of a run: ``estimator``, ``cycles``, ``rms_error`` and
    ``max_abs_error`` (state name → state units), ``nees_mean`` and ``nees_band_95`` ([low,
    high] for n states), ``frames_used`` (updates; the others were predicted through). With
    input-disturbance states after the plant's (``disturbance_names``), the error and NEES are
    the plant states' (their block of P) and ``disturbance`` holds the last estimate and its σ
    by name. Empty when there are no estimates."""
    if not estimates:
        return {}
    n_cycles = min(len(estimates), truth.shape[0])
    n = truth.shape[1]
    x_hat = np.array([e.x[:n] for e in estimates[:n_cycles]])
    error = x_hat - np.asarray(truth[:n_cycles], dtype=float)
    nees = np.array([_nees(err, e.P[:n, :n]) for err, e in zip(error, estimates[:n_cycles])])
    extra = {}
    if len(disturbance_names):
        last = estimates[n_cycles - 1]
        extra = {"disturbance": {
            "estimate": dict(zip(disturbance_names, last.x[n:].tolist())),
            "sigma": dict(zip(disturbance_names, np.sqrt(np.diag(last.P)[n:]).tolist()))}}
    dof = n_cycles * n
    return {"estimator": name, "cycles": int(n_cycles),
            "frames_used": int(sum(bool(e.updated) for e in estimates[:n_cycles])),
            "rms_error": dict(zip(state_names, np.sqrt(np.mean(error ** 2, axis=0)).tolist())),
            "max_abs_error": dict(zip(state_names, np.max(np.abs(error), axis=0).tolist())),
            "nees_mean": float(np.nanmean(nees)) if np.isfinite(nees).any() else float("nan"),
            "nees_band_95": [float(stats.chi2.ppf(0.025, dof) / n_cycles),
                             float(stats.chi2.ppf(0.975, dof) / n_cycles)], **extra}

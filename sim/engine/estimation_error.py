"""How well a run's estimator did: its error against the truth, and its consistency.

The error at cycle k is x̂⁺_k − x(t_k), x the truth's noise-free measurement of the flight-model
state (what a perfect sensor would have delivered). Consistency is the normalized estimation
error squared, NEES_k = e_kᵀ P_k⁻¹ e_k. A run's summary gives its mean over the run's N cycles
with the two-sided 95 % band of χ²(N·n)/N, which takes the cycles' errors as independent: they
are not (a run's errors are correlated from cycle to cycle), so that band is narrower than the
spread of one run's mean. The test of record is over Monte Carlo runs
(:func:`ensemble_consistency`: a campaign's ``consistency``), against a truth that has the
process noise the filter assumes (docs/estimation.md, "Consistency").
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


def nees_per_cycle(estimates: Sequence, truth: np.ndarray) -> np.ndarray:
    """NEES_k = e_kᵀ P_k⁻¹ e_k at every cycle of a run (over the states ``truth`` holds, their
    block of P; NaN where P is singular): the series a Monte Carlo consistency test averages
    over runs (:func:`ensemble_consistency`)."""
    n_cycles = min(len(estimates), truth.shape[0])
    if n_cycles == 0:
        return np.empty(0)
    n = truth.shape[1]
    error = np.array([e.x[:n] for e in estimates[:n_cycles]]) - np.asarray(truth[:n_cycles],
                                                                            dtype=float)
    return np.array([_nees(err, e.P[:n, :n]) for err, e in zip(error, estimates[:n_cycles])])


def estimation_summary(name: str, estimates: Sequence, truth: np.ndarray,
                       state_names: Sequence[str], disturbance_names: Sequence[str] = (),
                       nees: np.ndarray | None = None) -> dict:
    """The ``estimation`` summary of a run: ``estimator``, ``cycles``, ``rms_error`` and
    ``max_abs_error`` (state name → state units), ``nees_mean`` and ``nees_band_95`` ([low,
    high] for n states), ``frames_used`` (updates; the others were predicted through). With
    input-disturbance states after the plant's (``disturbance_names``), the error and NEES are
    the plant states' (their block of P) and ``disturbance`` holds the last estimate and its σ
    by name. Empty when there are no estimates. ``nees``: the run's :func:`nees_per_cycle`,
    when already computed."""
    if not estimates:
        return {}
    n_cycles = min(len(estimates), truth.shape[0])
    n = truth.shape[1]
    x_hat = np.array([e.x[:n] for e in estimates[:n_cycles]])
    error = x_hat - np.asarray(truth[:n_cycles], dtype=float)
    nees = nees_per_cycle(estimates, truth) if nees is None else nees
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


def ensemble_nees(series: Sequence[Sequence[float]], n: int) -> dict[str, np.ndarray]:
    """Per cycle k compared (N_k ≥ 2 runs reached it with a finite NEES): ``cycle``, ``runs``
    N_k, ``mean`` (the runs' mean NEES_k), ``low`` and ``high`` (the two-sided 95 % band of
    χ²(N_k·n)/N_k, ``n`` states). Runs of different lengths (a landing that comes sooner) leave
    the ensemble as they end."""
    series = [np.asarray(s, dtype=float) for s in series if len(s)]
    length = max((s.shape[0] for s in series), default=0)
    table = np.full((len(series), length), np.nan)
    for i, s in enumerate(series):
        table[i, :s.shape[0]] = s
    finite = np.isfinite(table)
    runs = finite.sum(axis=0)
    cycle = np.flatnonzero(runs >= 2)
    runs = runs[cycle]
    mean = np.where(finite, table, 0.0)[:, cycle].sum(axis=0) / runs
    return {"cycle": cycle, "runs": runs, "mean": mean,
            "low": stats.chi2.ppf(0.025, runs * n) / runs,
            "high": stats.chi2.ppf(0.975, runs * n) / runs}


def ensemble_consistency(series: Sequence[Sequence[float]], n: int) -> dict:
    """The Monte Carlo NEES test over runs (Bar-Shalom, Li & Kirubarajan, *Estimation with
    Applications*, §5.4.2) of :func:`ensemble_nees`: at each cycle the mean of the runs' NEES
    against the 95 % band of χ²(N_k·n)/N_k. Averaging over runs, not over one run's cycles, keeps
    the test's samples independent (a run's errors are correlated from cycle to cycle).

    Returns ``runs``, ``states``, ``cycles`` (compared), ``band_95`` (for all the runs),
    ``nees_ensemble_mean`` (the cycles' ensemble means, averaged), and ``in_band``,
    ``below_band``, ``above_band`` (fractions of the cycles compared; for a consistent filter
    ``in_band`` is about 0.95). Empty without series."""
    runs = sum(1 for s in series if len(s))
    cycles = ensemble_nees(series, n)
    if not runs or not cycles["cycle"].size:
        return {}
    mean, low, high = cycles["mean"], cycles["low"], cycles["high"]
    return {"runs": runs, "states": int(n), "cycles": int(mean.size),
            "band_95": [float(stats.chi2.ppf(0.025, runs * n) / runs),
                        float(stats.chi2.ppf(0.975, runs * n) / runs)],
            "nees_ensemble_mean": float(mean.mean()),
            "in_band": float(np.mean((mean >= low) & (mean <= high))),
            "below_band": float(np.mean(mean < low)), "above_band": float(np.mean(mean > high))}


def filter_table_summary(estimator) -> dict:
    """``filter_table`` of a θ-D filter's run: its ``source`` ("gain table": the rows stored
    with the law's, checked to be this design's; "designed at boot": the gain table held none),
    its ``rows`` and whether they ``converged``; nothing for the other estimators."""
    table = getattr(estimator, "table", None)
    source = getattr(estimator, "table_source", None)
    if table is None or source is None:
        return {}
    return {"filter_table": {"source": source, "rows": int(table.rows),
                             "converged": bool(table.converged)}}

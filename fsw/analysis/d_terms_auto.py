"""Automatic D terms (``d_terms = "auto"``): k and l of ε(s) = 1 − k e^{−l s} chosen at design
time from the actuator's limits and the initial-state envelope (docs/method.md, "Automatic D
terms").

T0 and the Lyapunov factors do not depend on the D terms; only the rows' ε does. So the table
is designed once, and each candidate (k, l) of a fixed ladder is scored by a prediction: the
closed loop of the flight model ẋ = f(x) + B(x) u over the whole horizon, from every state of
the envelope, with the law's own series (its guard included) at every gain row, the command
held over the row and limited as the actuator limits it (saturation, and the rate limit for
time-scheduled plants). All candidates and states are predicted at once (the batched law).

The rule:

1. **Terminal accuracy first.** Score: the worst predicted terminal cost ½ x(tf)ᵀ S_f x(tf) over
   the envelope's states (what the finite-horizon problem asks at tf). Candidates within
   :data:`TIE` of the best score are equivalent (the prediction is no finer than that).
2. **Then the smallest demand.** Among those, the smallest predicted peak of the law's command
   before the limit (the D terms' purpose, as the seed states it: a command insensitive to a
   large initial state), then the most damping (larger k, then smaller l).

k = 0 (no D terms) is a candidate: when damping only costs accuracy, the rule says so.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from fsw.errors import ConfigError, DesignError
from fsw.gains.design import eps_column
from fsw.gains.table import GainTable
from fsw.laws.thetad import ThetaDSettings
from fsw.plant import B_batch, Plant, f_batch, reference_context_of
from fsw.rk4 import rk4_step

#: k candidates besides 0 (no D terms): damping (0 < k < 1: the series faded in) and, as the
#: seed's own k = 1 − 1/‖T0A0 + A0ᵀT0‖₂ gives on the RLV (−0.27), emphasis (k < 0: the series
#: weighted up early)
K_LADDER = (-1.0, -0.5, -0.25, -0.1, 0.5, 0.75, 0.9, 0.95, 0.99)
#: l candidates as multiples of 1/tf (tf in the schedule unit): l·tf = 1, 2, 4, … 2048
L_TIMES_TF = tuple(2.0 ** j for j in range(12))
#: relative band of the terminal score within which candidates are equivalent
TIE = 0.05
#: RK4 steps of the flight model per gain row in the prediction
SUBSTEPS = 2


@dataclass(frozen=True)
class Limits:
    """What the actuator allows, per control: ``saturation`` (control units) and
    ``rate_limit`` (control units per second), None where not set."""

    saturation: np.ndarray | None = None
    rate_limit: np.ndarray | None = None


@dataclass(frozen=True)
class AutoChoice:
    """What the automatic choice predicts with (``d_terms = "auto"``): the online law's
    settings, the actuator's limits and the initial-state envelope (``x0_envelope``: per state
    name, a half-width about x0)."""

    settings: ThetaDSettings
    limits: Limits
    envelope: dict[str, Any]


def with_chosen_d_terms(table: GainTable, plant: Plant, x0: np.ndarray,
                        auto: AutoChoice) -> GainTable:
    """``table`` with the D terms :func:`choose` picks over the envelope about ``x0``."""
    states = initial_states(tuple(plant.state_names), x0, dict(auto.envelope))
    k, l, report = choose(plant, table, auto.settings, states, auto.limits)
    return with_d_terms(table, k, l, report)


def candidates(tf: float) -> list[tuple[float, float]]:
    """The (k, l) ladder: (0, 0) first, then every k of :data:`K_LADDER` with every l."""
    return [(0.0, 0.0)] + [(k, c / tf) for k in K_LADDER for c in L_TIMES_TF]


def initial_states(names: tuple[str, ...], x0: np.ndarray, box: dict[str, Any]) -> np.ndarray:
    """x0 and every corner of ``box`` (state name → [lo, hi]; the axes it does not name at
    x0), (S, n)."""
    x0 = np.asarray(x0, dtype=float)
    states = [x0]
    axes = []
    for name, bounds in box.items():
        if name not in names:
            raise ConfigError(f"key 'x0_envelope': unknown state {name!r}; states: {list(names)}")
        lo, hi = (float(v) for v in bounds)
        if not lo <= hi:
            raise ConfigError(f"key 'x0_envelope': {name} = {bounds!r}, expected lo <= hi")
        axes.append((names.index(name), (lo, hi)))
    if axes:
        grids = np.meshgrid(*[b for _, b in axes], indexing="ij")
        for corner in zip(*(g.ravel() for g in grids)):
            x = x0.copy()
            for (i, _), v in zip(axes, corner):
                x[i] = v
            states.append(x)
    return np.unique(np.stack(states), axis=0)


def predict(plant: Plant, table: GainTable, settings: ThetaDSettings, eps: np.ndarray,
            states: np.ndarray, limits: Limits) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closed-loop prediction for D-term columns ``eps`` (C, N) from ``states`` (S, n).

    Returns the terminal cost ½ x(tf)ᵀ S_f x(tf) (C, S) (inf where the prediction is not
    finite), the peak |u| of the law's command before the limit (C, S), and the final states
    (C, S, n)."""
    from fsw.laws.thetad_batch import BatchedThetaD

    n_cand, rows = eps.shape
    n_states, n = states.shape
    law = BatchedThetaD(plant, table, settings)
    x = np.tile(states, (n_cand, 1))
    eps_case = np.repeat(eps, n_states, axis=0)                     # (C·S, N)
    n_eps = max(settings.n_terms - 1, 0)
    peak = np.zeros(x.shape[0])
    ok = np.ones(x.shape[0], dtype=bool)
    last = None
    h = table.dt_ns * 1e-9
    timed = plant.schedule[0] == "t"
    with np.errstate(all="ignore"):
        for k in range(rows):
            e_k = np.repeat(eps_case[:, k, None], n_eps, axis=1)
            u, _, _ = law.evaluate(k, x, eps=e_k)             # one row for every case
            ok &= np.all(np.isfinite(u), axis=1)
            u = np.where(ok[:, None], u, 0.0)
            peak = np.maximum(peak, np.max(np.abs(u), axis=1))
            if limits.saturation is not None:
                u = np.clip(u, -limits.saturation, limits.saturation)
            if limits.rate_limit is not None and timed and last is not None:
                step = limits.rate_limit * h
                u = last + np.clip(u - last, -step, step)
            last = u
            x = _rk4(plant, x, u, h)
            ok &= np.all(np.isfinite(x), axis=1)
            x = np.where(ok[:, None], x, np.tile(states, (n_cand, 1)))
    s_f = table.arrays["s_f"]
    terminal = np.where(ok, 0.5 * np.einsum("ki,ij,kj->k", x, s_f, x), np.inf)
    return (terminal.reshape(n_cand, n_states), peak.reshape(n_cand, n_states),
            x.reshape(n_cand, n_states, n))


def _rk4(plant: Plant, x: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
    """x after h of ẋ = f(x) + B(x) u with u held, :data:`SUBSTEPS` RK4 steps (batched)."""
    def rate(_s: float, y: np.ndarray) -> np.ndarray:
        return f_batch(plant, y) + np.einsum("kij,kj->ki", B_batch(plant, y), u)

    for i in range(SUBSTEPS):
        x = rk4_step(rate, i * h / SUBSTEPS, x, h / SUBSTEPS)
    return x


def choose(plant: Plant, table: GainTable, settings: ThetaDSettings, states: np.ndarray,
           limits: Limits) -> tuple[float, float, dict[str, Any]]:
    """(k, l, report): the rule of the module docstring applied to :func:`candidates`.

    Raises
    ------
    ConfigError
        For a guard the batched law cannot predict (``hold``), a plant whose model has a
        context, or a discrete-form table.
    DesignError
        When no candidate's prediction stays finite.
    """
    if settings.guard == "hold":
        raise ConfigError("key 'd_terms': \"auto\" predicts the closed loop with the batched "
                          "law, which has no 'hold' guard; use guard = \"truncate\" or \"off\"")
    if reference_context_of(plant) is not None:
        raise ConfigError(f"key 'd_terms': \"auto\" is not available for plant "
                          f"'{plant.name}' (its model has a time-varying context)")
    if table.form != "continuous":
        raise ConfigError("key 'd_terms': \"auto\" is for the continuous law (discrete = false)")
    if settings.n_terms == 1:                        # T0 alone: no series for ε to weight
        return 0.0, 0.0, {"rule": "n_terms = 1: no series terms, so no D terms",
                          "candidates": 0, "states": int(states.shape[0]),
                          "saturation": None if limits.saturation is None
                          else limits.saturation.tolist(),
                          "rate_limit": None if limits.rate_limit is None
                          else limits.rate_limit.tolist(), "chosen": None,
                          "without_d_terms": None, "equivalent": 0}
    tf = table.tf_ns * 1e-9
    s = table.arrays["t_ns"][:table.cycles] * 1e-9
    ladder = candidates(tf)
    eps = np.stack([eps_column(k, l, s) for k, l in ladder])
    terminal, peak, x_final = predict(plant, table, settings, eps, states, limits)
    worst_t, worst_p = terminal.max(axis=1), peak.max(axis=1)
    finite = np.isfinite(worst_t)
    if not finite.any():
        raise DesignError("d_terms = \"auto\": the predicted closed loop is not finite for any "
                          "D-term candidate")
    best = float(worst_t[finite].min())
    band = finite & (worst_t <= best * (1.0 + TIE))
    order = sorted(np.flatnonzero(band), key=lambda i: (worst_p[i], -ladder[i][0], ladder[i][1]))
    pick = int(order[0])
    k, l = ladder[pick]

    def row(i: int) -> dict[str, Any]:
        return {"k": ladder[i][0], "l": ladder[i][1], "terminal_cost": float(worst_t[i]),
                "peak_command": float(worst_p[i]),
                "x_final_norm": float(np.max(np.linalg.norm(x_final[i], axis=1)))}

    report = {
        "rule": f"least predicted terminal cost (ties within {100 * TIE:g} %), then the "
                "smallest peak command before the limit, then the most damping",
        "candidates": len(ladder), "states": int(states.shape[0]),
        "saturation": None if limits.saturation is None else limits.saturation.tolist(),
        "rate_limit": None if limits.rate_limit is None else limits.rate_limit.tolist(),
        "chosen": row(pick), "without_d_terms": row(0),
        "equivalent": int(np.count_nonzero(band)),
    }
    return float(k), float(l), report


def with_d_terms(table: GainTable, k: float, l: float, report: dict[str, Any]) -> GainTable:
    """``table`` with its rows' ε = 1 − k e^{−l s} and the choice recorded in its metadata."""
    eps_col = eps_column(k, l, table.arrays["t_ns"][:table.cycles] * 1e-9)
    arrays = dict(table.arrays)
    arrays["eps"] = np.repeat(eps_col[:, None], table.arrays["eps"].shape[1], axis=1)
    meta = {**table.meta, "d_terms": k != 0.0, "d_k": float(k), "d_l": float(l),
            "d_terms_auto": report}
    return replace(table, meta=meta, arrays=arrays, content_hash="")


def describe(report: dict[str, Any]) -> str:
    """One line on an automatic D-term choice (a table's ``d_terms_auto``): what was chosen,
    what it predicted, and what no D terms predicted (``thetad run`` and ``thetad inspect``)."""
    c, none = report.get("chosen"), report.get("without_d_terms")
    if c is None or none is None:
        return str(report.get("rule", ""))
    chosen = "none (k = 0)" if c["k"] == 0.0 else f"k = {c['k']:g}, l = {c['l']:.4g}"
    return (f"{chosen} of {report['candidates']} candidates from {report['states']} initial "
            f"state(s): predicted |x(tf)| {c['x_final_norm']:.4g}, terminal cost "
            f"{c['terminal_cost']:.4g}, peak command {c['peak_command']:.4g} (no D terms: "
            f"{none['x_final_norm']:.4g}, {none['terminal_cost']:.4g}, "
            f"{none['peak_command']:.4g}); rule: {report['rule']}")

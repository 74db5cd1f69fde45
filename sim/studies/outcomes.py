"""A run's key outcomes as flat numbers, and its scenario's acceptance (campaigns, fault
campaigns): what the seed's figures show for it. The kinds and their acceptance are in
:mod:`sim.truth.outcomes`.
"""

from __future__ import annotations

from typing import Any

from sim.truth.outcomes import outcome_of


def key_outcomes(summary: dict[str, Any]) -> dict[str, float]:
    """``cost`` (the sum over followers for consensus), ``u_max`` (peak |command|), the
    outcome kind's own figures: ``sink_ftps``, ``h_ft``, ``gamma_deg`` (RLV), ``tracking_mm``
    (J2), ``docking_max`` (consensus), ``final_norm`` (others); and for a run flown on an
    estimator its estimation error, ``rms_err_<state>`` (state units), and ``nees_mean``."""
    cost = summary["cost"]
    return {"cost": float(sum(cost) if isinstance(cost, list) else cost),
            "u_max": float(max(summary["u_max_abs"])), **outcome_of(summary).figures(summary),
            **trip_counts(summary), **estimation_figures(summary)}


def estimation_figures(summary: dict[str, Any]) -> dict[str, float]:
    """``rms_err_<state>`` per state and ``nees_mean`` of a run's ``estimation`` (none without
    an estimator)."""
    estimation = summary.get("estimation")
    if not estimation:
        return {}
    return {**{f"rms_err_{name}": float(v) for name, v in estimation["rms_error"].items()},
            "nees_mean": float(estimation["nees_mean"])}


def trip_counts(summary: dict[str, Any]) -> dict[str, int]:
    """``guard_trips`` when the summary counts guard codes: the cycles the guard truncated the
    series, plus the one cycle a ``hold`` guard latched (the cycles after it hold, they do
    not trip); and, for a run checked against a convergence certificate,
    ``trips_in_certified`` (those at states it certifies: the cycle event
    ``guard_trip_in_certified_region``). The batched campaign path counts no guard codes."""
    guard = summary.get("guard")
    if not isinstance(guard, dict):
        return {}
    out = {"guard_trips": int(guard.get("truncated", 0)) + (1 if guard.get("held") else 0)}
    if summary.get("config", {}).get("certificate"):
        out["trips_in_certified"] = int(summary.get("events", {}).get(
            "guard_trip_in_certified_region", 0))
    return out


def accepted(summary: dict[str, Any]) -> bool:
    """Whether the run meets its scenario's acceptance (:mod:`sim.truth.outcomes`)."""
    return outcome_of(summary).accepted(summary)


def run_summary(scenario, gains_path, design: bool = False, log_path=None,
                keep_nees: bool = False) -> dict[str, Any]:
    """Run one scenario (single vehicle or consensus) and return its JSON summary (with
    ``keep_nees``: and its ``nees_per_cycle``, :func:`sim.engine.kinds.run_and_summarize`)."""
    from sim.engine.kinds import run_and_summarize
    from sim.engine.run import outputs_of

    return run_and_summarize(scenario, gains_path, design=design, outputs=outputs_of(log_path),
                             keep_nees=keep_nees)

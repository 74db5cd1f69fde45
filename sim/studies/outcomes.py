"""A run's key outcomes as flat numbers, and each scenario's acceptance (campaigns, fault
campaigns): what the seed's figures show for it.

| scenario kind | accepted when |
|---|---|
| RLV (``touchdown``) | touchdown ok (|h| ≤ 1 ft, |γ| < 1°, sink < 9 ft/s at X_f) |
| J2 formation (``tracking``) | tracking position error at tf ≤ 1 cm |
| consensus (``docking``) | every follower's docking position error ≤ 2e-3 length units |
| others | final ‖x‖ ≤ 0.1 |
"""

from __future__ import annotations

from typing import Any

TRACKING_MAX_M = 0.01
DOCKING_MAX = 2e-3
FINAL_NORM_MAX = 0.1


def key_outcomes(summary: dict[str, Any]) -> dict[str, float]:
    """``cost`` (the sum over followers for consensus), ``u_max`` (peak |command|), and the
    scenario's own: ``sink_ftps``, ``h_ft``, ``gamma_deg`` (RLV), ``tracking_mm`` (J2),
    ``docking_max`` (consensus), ``final_norm`` (others)."""
    cost = summary["cost"]
    out: dict[str, float] = {"cost": float(sum(cost) if isinstance(cost, list) else cost),
                             "u_max": float(max(summary["u_max_abs"]))}
    if "touchdown" in summary:
        td = summary["touchdown"]
        out.update(sink_ftps=td["sink_rate_ftps"], h_ft=td["h_ft"], gamma_deg=td["gamma_deg"])
    elif "tracking" in summary:
        out["tracking_mm"] = summary["tracking"]["position_error_m"] * 1e3
    elif "docking" in summary:
        out["docking_max"] = max(summary["docking"]["position_error"])
    else:
        out["final_norm"] = summary["final_state_norm"]
    return out


def accepted(summary: dict[str, Any]) -> bool:
    """Whether the run meets its scenario's acceptance (module docstring)."""
    if "touchdown" in summary:
        return bool(summary["touchdown"]["ok"])
    if "tracking" in summary:
        return summary["tracking"]["position_error_m"] <= TRACKING_MAX_M
    if "docking" in summary:
        return max(summary["docking"]["position_error"]) <= DOCKING_MAX
    return summary["final_state_norm"] <= FINAL_NORM_MAX


def run_summary(scenario, gains_path, design: bool = False, log_path=None) -> dict[str, Any]:
    """Run one scenario (single vehicle or consensus) and return its JSON summary."""
    from sim.engine.kinds import run_and_summarize
    from sim.engine.run import outputs_of

    return run_and_summarize(scenario, gains_path, design=design, outputs=outputs_of(log_path))

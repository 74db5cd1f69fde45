"""A small fault campaign: a handful of faults × the four scenarios, one outcome table.

Each fault's window opens at 25 % of the scenario's nominal run and lasts 10 % of it (the
RLV's nominal run is its 63-s landing). The gain table is designed once per scenario.
Acceptance: :mod:`sim.studies.outcomes`.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any, Callable

from sim.studies.outcomes import accepted, run_summary
from sim.truth.outcomes import outcome_of
from config.scenario import load_scenario

#: The faults tried (besides the fault-free baseline); windows are filled in per scenario.
CAMPAIGN_FAULTS: dict[str, dict[str, Any]] = {
    "none": {},
    "sensor_dropout": {"kind": "sensor_dropout"},
    "sensor_nan": {"kind": "sensor_nan"},
    "sensor_stale": {"kind": "sensor_stale"},
    "sensor_bias": {"kind": "sensor_bias"},
    "actuator_stuck": {"kind": "actuator_stuck"},
    "actuator_lost": {"kind": "actuator_lost"},
    "cpu_overload": {"kind": "cpu_overload"},
}

#: Nominal run length (s) and a sensor bias (measurement units: RLV h +5 ft, J2 ρ_x +10 cm,
#: consensus r_x of the first follower +1e-3 = 9 km).
_SCENARIO = {
    "benchmark2d": {"length_s": 4.0, "bias": 0.5},
    "rlv": {"length_s": 63.0, "bias": [0.0, 0.0, 5.0, 0.0]},
    "j2formation": {"length_s": 5820.0, "bias": [1e-4, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]},
    "consensus": {"length_s": 8.0, "bias": [1e-3, 0, 0, 0, 0, 0]},
}
#: CPU overload: 2 ms added to each step in the window against a 1-ms budget on every scenario
#: (overrun policy ``anytime``: late commands are still used, the slips are counted).
OVERLOAD_US, OVERLOAD_BUDGET_US = 2000.0, 1000.0


def _fault(name: str, scenario: str) -> list[dict[str, Any]]:
    if name == "none":
        return []
    cfg = _SCENARIO[scenario]
    fault = {**CAMPAIGN_FAULTS[name], "start_s": 0.25 * cfg["length_s"],
             "end_s": 0.35 * cfg["length_s"]}
    if name == "sensor_bias":
        fault["bias"] = cfg["bias"]
    if name == "cpu_overload":
        fault["extra_us"] = OVERLOAD_US
    return [fault]


def _outcome(summary: dict[str, Any]) -> tuple[bool, str]:
    return accepted(summary), outcome_of(summary).note(summary)


def _degradation(summary: dict[str, Any]) -> str:
    events = {k: v for k, v in summary.get("events", {}).items() if k != "none"}
    slips = summary.get("timing", {}).get("slips", 0)
    parts = [f"{k} {v}" for k, v in events.items()] + ([f"slips {slips}"] if slips else [])
    return ", ".join(parts) or "-"


def run_campaign(scenarios: list[str], faults: list[str],
                 progress: Callable[[str, str], None] | None = None) -> list[dict[str, Any]]:
    """Run every (scenario, fault) pair; one row per pair."""
    from fsw.gains import table as gain_table
    from sim.engine.run import design_for

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in scenarios:
            base = load_scenario(name, {})
            gains = Path(tmp) / f"{name}.npz"
            gain_table.save(design_for(base), gains)
            for fault in faults:
                if progress is not None:
                    progress(name, fault)
                overrides: dict[str, Any] = {"faults": _fault(fault, name)}
                if fault == "cpu_overload":
                    overrides["budget_us"] = OVERLOAD_BUDGET_US
                summary = run_summary(load_scenario(name, overrides), gains)
                ok, note = _outcome(summary)
                rows.append({"scenario": name, "fault": fault,
                             "window_s": [f["start_s"] for f in _fault(fault, name)]
                             + [f["end_s"] for f in _fault(fault, name)],
                             "accepted": ok, "outcome": note,
                             "degradation": _degradation(summary)})
    return rows

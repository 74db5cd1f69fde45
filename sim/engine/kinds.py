"""Run kinds: how a scenario's ``kind`` is run, summarized and printed. With
:func:`config.plan.plan_of` (the vehicles and the formation's plan) and
:func:`config.assembly.build_flight` (the flight side), these are the only places that tell
single-vehicle runs from formations.

| kind | runner | summary | text |
|---|---|---|---|
| ``single`` | :func:`sim.engine.run.run_scenario` | :func:`sim.engine.summary.summarize` | :func:`sim.engine.summary.format_text` |
| ``consensus`` | :func:`sim.engine.formation_run.run_consensus` | :func:`sim.engine.summary.summarize_consensus` | :func:`sim.engine.summary.format_consensus_text` |
"""

from __future__ import annotations

import os
from typing import Any, Callable, Mapping

from config.scenario import Scenario


def run_and_summarize(scenario: Scenario, gains_path: str | os.PathLike[str], design: bool = True,
                      progress: Callable[[int, int], None] | None = None,
                      outputs: Mapping[str, Mapping[str, Any]] | None = None,
                      keep_nees: bool = False) -> dict[str, Any]:
    """Run the scenario with the observers ``outputs`` and return its JSON summary; with
    ``keep_nees``, a run flown on an estimator adds ``nees_per_cycle`` (its NEES at every cycle,
    to 6 significant digits: what a campaign's consistency test averages over runs)."""
    run, summarize, _ = _kind(scenario)
    result = run(scenario, gains_path, design=design, progress=progress,
                 outputs=dict(outputs or {}))
    summary = summarize(result)
    nees = getattr(result, "nees", None)
    if keep_nees and nees is not None:
        summary["nees_per_cycle"] = [float(f"{v:.6g}") for v in nees.tolist()]
    return summary


def format_summary(scenario: Scenario, summary: dict[str, Any]) -> str:
    """The human-readable table of a summary of this scenario's kind."""
    return _kind(scenario)[2](summary, scenario.plant)


def _kind(scenario: Scenario):
    if scenario.cfg.kind == "consensus":
        from sim.engine.formation_run import run_consensus
        from sim.engine.summary import format_consensus_text, summarize_consensus

        return run_consensus, summarize_consensus, format_consensus_text
    from sim.engine.run import run_scenario
    from sim.engine.summary import format_text, summarize

    return run_scenario, summarize, format_text

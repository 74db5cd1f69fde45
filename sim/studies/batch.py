"""The batched fast path: K cases of one scenario run together, θ-D and truth vectorized.

For campaigns in ``fast`` pacing with no per-case telemetry. Supported: single-vehicle scenarios
with the plant's own truth (``truth = "plant"``), scheduled on time, the θ-D law with the
``truncate`` or ``off`` guard, no sensor or actuator models and no faults — the cases may differ
in their initial state only. Everything else is refused with the reason (the campaign then runs
its cases one by one). Per cycle: the batched law (:mod:`fsw.laws.thetad_batch`) on every
case's state, then one step of the batched plant truth
(:class:`sim.truth.plant_truth.PlantTruthBatch`: the one-case truth's ẏ and RK4, vectorized);
the costs are assembled by :mod:`sim.engine.costs` as for every other run.

Without a sensor model the frame is the truth state and the flight executive's modes never
leave ACTIVE, so the one-case path runs the law on every cycle too: the two agree to rounding
(tested, 1e-10 relative).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from fsw.gains.match import load_matching
from config.plan import plan_of
from config.scenario import Scenario
from fsw.laws.thetad_batch import BatchedThetaD
from fsw.plant import FrameModel
from sim.engine.costs import CostTerms, terminal_cost
from sim.truth.plant_truth import PlantTruthBatch


def unsupported_reason(scenario: Scenario) -> str | None:
    """Why ``scenario`` cannot take the batched path (None when it can)."""
    plant = scenario.plant
    checks = [
        (scenario.cfg.kind != "consensus", "multi-vehicle (consensus) runs"),
        (scenario.cfg.truth == "plant", f"truth '{scenario['truth']}' (only the plant's own)"),
        (plant.schedule[0] == "t", f"plants scheduled on '{plant.schedule[0]}'"),
        (scenario.cfg.controller == "thetad", f"controller '{scenario['controller']}'"),
        (not scenario.cfg.discrete, "discrete-form tables (the batched law is the continuous one)"),
        (scenario.cfg.guard in ("truncate", "off"), f"guard '{scenario['guard']}'"),
        (scenario.cfg.pacing == "fast", f"pacing '{scenario['pacing']}'"),
        (not scenario.cfg.faults, "faults"),
        (not {k for k in scenario.cfg.sensor if k != "seed"}, "a sensor model"),
        (not scenario.cfg.actuator, "an actuator model"),
        (not scenario.cfg.process_noise, "process noise on the truth"),
        (not scenario.cfg.certificate, "a convergence certificate (its trips are cycle events)"),
        (scenario.cfg.estimator == "none", f"estimator '{scenario.cfg.estimator}'"),
        (not isinstance(plant, FrameModel),
         "plants with a flight-model context or feed-forward"),
    ]
    for ok, what in checks:
        if not ok:
            return f"the batched path does not take {what}"
    return None


def run_batch(scenarios: list[Scenario], gains_path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Run the cases together; one summary per case with the keys the campaign reads
    (``cost``, ``cost_terms``, ``u_max_abs``, ``final_state``, ``final_state_norm``)."""
    first = scenarios[0]
    reason = unsupported_reason(first)
    if reason is not None:
        raise ValueError(reason)
    plan = plan_of(first)                  # the cases differ in their initial states alone
    plant, clock, w = plan.plant, plan.clock, plan.weights
    table = load_matching(gains_path, plan.table_basis.design)
    law = BatchedThetaD(plant, table, plan.settings)
    period_ns = clock.period_ns
    truth = PlantTruthBatch(plant, np.stack([np.asarray(s.x0, dtype=float) for s in scenarios]),
                            clock.truth_substeps, w.Q, w.R)
    u_max = np.zeros((len(scenarios), plant.m))
    rows = np.empty(len(scenarios), dtype=np.int64)
    for k in range(clock.cycles):
        rows.fill(min(k, table.cycles - 1))
        u, _ = law.step(rows, truth.x)
        np.maximum(u_max, np.abs(u), out=u_max)
        truth.propagate(u, period_ns)
    x_end, state, control = truth.x, truth.state_cost, truth.control_cost
    out = []
    for i in range(len(scenarios)):
        x_f = x_end[i]
        costs = CostTerms(terminal_cost(w.S_f, x_f), float(state[i]), float(control[i]))
        out.append({"cost": costs.total, "cost_terms": costs.as_dict(),
                    "u_max_abs": u_max[i].tolist(),
                    "final_state": dict(zip(plant.state_names, x_f.tolist())),
                    "final_state_norm": float(np.linalg.norm(x_f))})
    return out

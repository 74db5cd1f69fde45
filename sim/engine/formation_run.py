"""A leader–follower (consensus) run (seed 4.1): a leader and N followers, each follower's
flight software its own executive and law instance, all against their own truths, through the
one cycle engine (:func:`sim.engine.run.execute`).

Per cycle: every satellite's truth is measured by its own sensor (seeded per vehicle); each
follower's flight software receives its own frame, the leader's broadcast state if it is pinned
and its neighbours' broadcast states (their measured states of the same cycle, optionally
delayed), and returns a command; the truths integrate with the commands held. The leader is
uncontrolled. The gain table is designed once (A0 = the leader's A at t0, shared by all) and every
follower boots from the same file. Modes, rate groups and the budget apply to every follower.

Costs per follower: ``cost`` is the seed's eq. 4.6 on the follower's own state x_i (the reading
that reproduces the seed's ~5.1e3); ``cost_docking`` is the same functional on the docking error
x_i − x_0 (state part by the trapezoidal rule on the cycle samples, control part exact).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from fsw.weights import Weights
from config.consensus import LEADER
from config.scenario import Scenario
from fsw.executive.cycle_log import CycleLog
from sim.engine.costs import cost_terms_of, terminal_cost
from sim.engine.loop import LoopRun, VehicleModels
from sim.engine.run import execute, outputs_of


@dataclass
class ConsensusResult:
    """Arrays of a consensus run: index 0 of the satellite axis is the leader."""

    scenario: Scenario
    names: tuple[str, ...]
    t_ns: np.ndarray                       # (K+1,)
    x: np.ndarray                          # (K+1, N+1, n) truth states
    u: np.ndarray                          # (K, N, m) follower commands
    errors: np.ndarray                     # (K, N, n) consensus errors used
    records: list[CycleLog]                # per follower: its CycleRecords, in columns
    cost: list[float]
    cost_terms: list[dict[str, float]]
    cost_docking: list[float]
    table_hash: str
    table_meta: dict
    length_km: float
    wall_s: float
    extra: dict = field(default_factory=dict)


def _docking(loop: LoopRun, vehicles: list[VehicleModels], w: Weights
             ) -> tuple[list[dict[str, float]], list[float], np.ndarray]:
    """Per follower: J's parts (eq. 4.6 on x_i), J on the docking error x_i − x_0, and the
    (K+1, N+1, n) states, with the plan's weights ``w``."""
    xs = np.stack([np.asarray(loop.tracks[v.name].truth_state) for v in vehicles], axis=1)
    dt_s = loop.period_ns * 1e-9
    terms, docking = [], []
    for i, v in enumerate(vehicles[1:]):
        costs = cost_terms_of(v.truth, w.S_f)
        terms.append(costs.as_dict())
        d = xs[:, i + 1] - xs[:, 0]
        integrand = 0.5 * np.einsum("ki,ij,kj->k", d, w.Q, d)
        state = float(np.sum(0.5 * (integrand[1:] + integrand[:-1])) * dt_s)
        docking.append(terminal_cost(w.S_f, d[-1]) + state + costs.control)
    return terms, docking, xs


def consensus_outcomes(loop: LoopRun, vehicles: list[VehicleModels], plan
                       ) -> tuple[dict, tuple[list[dict[str, float]], list[float], np.ndarray]]:
    """(each follower's outcome by name: its docking errors, J and its parts; and the
    (terms, docking costs, states) they were computed from) of a formation's loop (in process
    or over the HIL link)."""
    length_km = plan.formation.length_km
    terms, docking, xs = _docking(loop, vehicles, plan.weights)
    pos, vel = docking_errors(xs[-1])
    by_vehicle = {v.name: {"docking": {"position_error": pos[i], "velocity_error": vel[i],
                                       "position_error_km": pos[i] * length_km},
                           "cost": terms[i]["terminal"] + terms[i]["state"] + terms[i]["control"],
                           "cost_docking": docking[i],
                           "state_cost": terms[i]["state"], "control_cost": terms[i]["control"]}
                  for i, v in enumerate(vehicles[1:])}
    return by_vehicle, (terms, docking, xs)


def run_consensus(scenario: Scenario, gains_path: str | os.PathLike[str], design: bool = True,
                  progress: Callable[[int, int], None] | None = None,
                  log_path: str | os.PathLike[str] | None = None,
                  flush_every: int = 100,
                  rrd_path: str | os.PathLike[str] | None = None,
                  outputs: dict | None = None) -> ConsensusResult:
    """Run the leader–follower scenario end to end; with ``log_path``, every cycle of every
    vehicle goes to that MCAP file (messages carry ``vehicle``)."""
    computed: dict = {}

    def outcomes(loop: LoopRun, vehicles: list[VehicleModels], plan) -> dict:
        by_vehicle, computed["docking"] = consensus_outcomes(loop, vehicles, plan)
        return by_vehicle

    if outputs is None:
        outputs = outputs_of(log_path, flush_every, rrd_path=rrd_path)
    run = execute(scenario, gains_path, design, progress, outputs, outcomes)
    loop, segment = run.loop, run.segment
    names = tuple(segment.controlled)
    terms, docking, xs = computed["docking"]               # computed once, for the outcomes
    executives = [segment.executives[name] for name in names]
    budgets = [e.fsw.budget for e in executives]
    return ConsensusResult(
        scenario=scenario, names=names, t_ns=np.asarray(loop.tracks[LEADER].t_ns, dtype=np.int64),
        x=xs, u=np.stack([np.asarray(loop.tracks[name].u) for name in names], axis=1),
        errors=np.asarray(segment.errors),
        records=[e.records for e in executives],
        cost=[t["terminal"] + t["state"] + t["control"] for t in terms], cost_terms=terms,
        cost_docking=docking, table_hash=run.table.content_hash, table_meta=dict(run.table.meta),
        length_km=run.plan.formation.length_km, wall_s=loop.wall_s,
        extra={"faults": run.faults.summary(), "fault_events": run.faults.events,
               "slips": sum(b.counters.slips for b in budgets),
               "budget_us": budgets[0].budget_ns / 1e3, "log": run.log,
               "pacing": scenario.cfg.pacing, "design_s": run.design_s,
               "design_cached": run.design_cached,
               "truth_path": run.vehicles[0].truth.path, "gains_path": run.gains_path,
               "tick_path": executives[0].tick_path, "tick_reason": executives[0].tick_reason,
               "modes": {name: list(e.modes.changes) for name, e in zip(names, executives)}})


def docking_errors(x_f: np.ndarray) -> tuple[list[float], list[float]]:
    """‖r_i − r_0‖ and ‖v_i − v_0‖ of every follower at the end (length, velocity units)."""
    pos = [float(np.linalg.norm(x_f[i, :3] - x_f[0, :3])) for i in range(1, x_f.shape[0])]
    vel = [float(np.linalg.norm(x_f[i, 3:] - x_f[0, 3:])) for i in range(1, x_f.shape[0])]
    return pos, vel

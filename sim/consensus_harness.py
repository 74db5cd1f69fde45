"""The consensus harness (seed 4.1): a leader and N followers, each follower's flight software its
own law instance, all against their own two-body truths.

Per cycle: every satellite's truth is measured by its own sensor (seeded per follower); each
follower's flight software receives its own frame, the leader's broadcast state if it is pinned
and its neighbours' broadcast states (their measured states of the same cycle, optionally
delayed), and returns a command; the truths integrate with the commands held. The leader is
uncontrolled. The gain table is designed once (A0 = the leader's A at t0, shared by all) and every
follower boots from the same file.

Costs per follower: ``cost`` is the seed's eq. 4.6 on the follower's own state x_i (the reading
that reproduces the seed's ~5.1e3); ``cost_docking`` is the same functional on the docking error
x_i − x_0 (state part by the trapezoidal rule on the cycle samples, control part exact).
"""

from __future__ import annotations

import os
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from fsw.budget import CycleBudget
from fsw.consensus import ConsensusFollower, ConsensusGraph
from fsw.errors import ConfigError
from fsw.flight_software import CycleRecord, FlightSoftware
from fsw.gains import table as gain_table
from sim.faults import FaultPlan
from sim.harness import design_for, run_metadata, settings_of, weights_of
from sim.telemetry_publisher import CyclePublisher
from telemetry.mcap_sink import McapSink
from telemetry.messages import EVENT
from sim.scenario import Scenario
from sim.sensors import SensorModel
from sim.actuators import ActuatorModel
from sim.truth.plant_truth import PlantTruth

CONSENSUS_KEYS = ("followers", "names", "adjacency", "pinning", "coupling", "delay_cycles",
                  "length_km", "time_unit_s")


@dataclass
class ConsensusResult:
    """Arrays of a consensus run: index 0 of the satellite axis is the leader."""

    scenario: Scenario
    names: tuple[str, ...]
    t_ns: np.ndarray                       # (K+1,)
    x: np.ndarray                          # (K+1, N+1, n) truth states
    u: np.ndarray                          # (K, N, m) follower commands
    errors: np.ndarray                     # (K, N, n) consensus errors used
    records: list[list[CycleRecord]]
    cost: list[float]
    cost_terms: list[dict[str, float]]
    cost_docking: list[float]
    table_hash: str
    table_meta: dict
    length_km: float
    wall_s: float
    extra: dict = field(default_factory=dict)


def _config(scenario: Scenario) -> dict[str, Any]:
    cfg = scenario["consensus"]
    unknown = sorted(set(cfg) - set(CONSENSUS_KEYS))
    if unknown:
        raise ConfigError(f"key 'consensus': unknown entries {unknown}; known: {list(CONSENSUS_KEYS)}")
    for key in ("followers", "adjacency", "pinning", "coupling"):
        if key not in cfg:
            raise ConfigError(f"key 'consensus.{key}' is required")
    return cfg


def follower_names(scenario: Scenario) -> list[str]:
    """The followers' names (``consensus.names``, default follower1 … followerN)."""
    cfg = _config(scenario)
    return list(cfg.get("names", [f"follower{i + 1}" for i in range(len(cfg["followers"]))]))


def build_followers(scenario: Scenario, table, budgets: list[CycleBudget]) -> list[ConsensusFollower]:
    """Every follower's flight software (one law instance each, all on ``table``), with its
    budget; used by the run and by ``thetad verify``."""
    cfg = _config(scenario)
    names = follower_names(scenario)
    graph = ConsensusGraph.from_config(cfg["adjacency"], cfg["pinning"], names)
    return [ConsensusFollower(i, graph, FlightSoftware(scenario.plant, table, scenario["controller"],
                                                       settings_of(scenario), budgets[i]),
                              float(cfg["coupling"]), int(cfg.get("delay_cycles", 0)))
            for i in range(len(names))]


def run_consensus(scenario: Scenario, gains_path: str | os.PathLike[str], design: bool = True,
                  progress: Callable[[int, int], None] | None = None,
                  log_path: str | os.PathLike[str] | None = None,
                  flush_every: int = 100) -> ConsensusResult:
    """Run the leader–follower scenario end to end (``fast`` pacing); with ``log_path``, every
    cycle of every vehicle goes to that MCAP file (messages carry ``vehicle``)."""
    cfg = _config(scenario)
    plant = scenario.plant
    followers0 = [np.asarray(f, dtype=float) for f in cfg["followers"]]
    names = follower_names(scenario)
    if len(names) != len(followers0) or any(f.shape != (plant.n,) for f in followers0):
        raise ConfigError(f"key 'consensus.followers': expected {len(names)} states of {plant.n} "
                          f"entries")
    graph = ConsensusGraph.from_config(cfg["adjacency"], cfg["pinning"], names)
    if design:
        gain_table.save(design_for(scenario), gains_path)
    table = gain_table.load(Path(gains_path))
    w = weights_of(scenario)
    dt_ns = table.dt_ns
    substeps = int(scenario["truth_substeps"])
    truths = [PlantTruth(plant, scenario.x0, substeps, w.Q, w.R)]
    truths += [PlantTruth(plant, f, substeps, w.Q, w.R) for f in followers0]
    sensor_cfg = dict(scenario["sensor"])
    base_seed = int(sensor_cfg.pop("seed", 0))
    sensors = [SensorModel(plant.n, seed=base_seed + i, **sensor_cfg) for i in range(len(truths))]
    actuators = [ActuatorModel.from_config(plant.m, scenario["actuator"]) for _ in followers0]
    budgets = [CycleBudget(scenario.budget_ns_for(dt_ns), scenario["overrun"]) for _ in names]
    flights = build_followers(scenario, table, budgets)
    sink = None
    publishers: list[CyclePublisher] = []
    if log_path is not None:
        sink = McapSink(log_path, run_metadata(scenario, table), flush_every)
        sink.attach("gains.npz", Path(gains_path).read_bytes())
        publishers = [CyclePublisher(sink, plant.state_names, plant.state_names, plant.state_names,
                                     plant.control_names, "plant", budgets[0].budget_ns, vehicle)
                      for vehicle in ["leader", *names]]
    cycles = table.cycles
    n_f = len(followers0)
    xs = np.zeros((cycles + 1, n_f + 1, plant.n))
    us = np.zeros((cycles, n_f, plant.m))
    errs = np.zeros((cycles, n_f, plant.n))
    records: list[list[CycleRecord]] = [[] for _ in followers0]
    zero_u = np.zeros(plant.m)
    applied_before = [zero_u] * len(names)
    every = max(1, cycles // 200)
    faults = FaultPlan(scenario["faults"], plant.n, names)
    t_wall = time.perf_counter()
    try:
        for k in range(cycles):
            t_k = k * dt_ns
            for detail in faults.transitions(k, t_k):
                if sink is not None:          # the run's event, not one vehicle's
                    sink.publish(EVENT, k, t_k, {"kind": "fault", "detail": detail})
            frames = [s.measure(t_k, tr.x) for s, tr in zip(sensors, truths)]
            frames[1:] = [faults.sensor(f, name) for f, name in zip(frames[1:], names)]
            for flight, name in zip(flights, names):
                flight.fsw.injected_load_ns = faults.load_ns(t_k, name)
            for j, tr in enumerate(truths):
                xs[k, j] = tr.x
            leader_msg = frames[0].x
            peer_msgs = {i: frames[i + 1].x for i in range(n_f)}
            commands = []
            for i, flight in enumerate(flights):
                cmd, rec, e = flight.on_frames(frames[i + 1], peer_msgs,
                                               leader_msg if graph.g[i] > 0 else None)
                us[k, i] = cmd.u
                errs[k, i] = e
                records[i].append(rec)
                commands.append(cmd)
            truths[0].propagate(zero_u, dt_ns)
            applied = [faults.actuator(t_k, actuators[i].apply(us[k, i], dt_ns),
                                       applied_before[i], names[i]) for i in range(n_f)]
            applied_before = applied
            for i in range(n_f):
                truths[i + 1].propagate(applied[i], dt_ns)
            if publishers:
                publishers[0].observed(k, t_k, xs[k, 0], frames[0])
                for i in range(n_f):
                    publishers[i + 1].cycle(k, t_k, xs[k, i + 1], frames[i + 1], commands[i],
                                            applied[i], records[i][-1], truths[i + 1].state_cost,
                                            truths[i + 1].control_cost)
            if progress is not None and (k % every == 0 or k == cycles - 1):
                progress(k + 1, cycles)
        wall_s = time.perf_counter() - t_wall
        if publishers:
            for i, b in enumerate(budgets):
                for ev in b.events:
                    publishers[i + 1].event(ev.cycle, ev.cycle * dt_ns, ev.kind, ev.detail)
    except BaseException:
        if sink is not None:
            sink.close()
        raise
    for j, tr in enumerate(truths):
        xs[cycles, j] = tr.x
    t_ns = np.arange(cycles + 1, dtype=np.int64) * dt_ns
    dt_s = dt_ns * 1e-9
    costs, terms, docking = [], [], []
    for i in range(n_f):
        tr = truths[i + 1]
        terminal = 0.5 * float(tr.x @ w.S_f @ tr.x)
        terms.append({"terminal": terminal, "state": tr.state_cost, "control": tr.control_cost})
        costs.append(terminal + tr.state_cost + tr.control_cost)
        d = xs[:, i + 1] - xs[:, 0]
        integrand = 0.5 * np.einsum("ki,ij,kj->k", d, w.Q, d)
        state = float(np.sum(0.5 * (integrand[1:] + integrand[:-1])) * dt_s)
        docking.append(0.5 * float(d[-1] @ w.S_f @ d[-1]) + state + tr.control_cost)
    result = ConsensusResult(
        scenario=scenario, names=tuple(names), t_ns=t_ns, x=xs, u=us, errors=errs,
        records=records, cost=costs, cost_terms=terms, cost_docking=docking,
        table_hash=table.content_hash, table_meta=dict(table.meta),
        length_km=float(cfg.get("length_km", 9000.0)), wall_s=wall_s,
        extra={"faults": faults.summary(), "fault_events": faults.events,
               "slips": sum(b.counters.slips for b in budgets),
               "budget_us": budgets[0].budget_ns / 1e3})
    if sink is not None:
        try:
            summary = summarize_consensus(result)
            for i, name in enumerate(names):
                publishers[i + 1].outcome(cycles, cycles * dt_ns, {
                    "docking": {key: values[i] for key, values in summary["docking"].items()},
                    "cost": costs[i], "cost_docking": docking[i],
                    "state_cost": terms[i]["state"], "control_cost": terms[i]["control"]})
        finally:
            sink.close()
        result.extra["log"] = {"path": str(log_path), "messages": sink.messages,
                               "bytes": Path(log_path).stat().st_size}
    return result


def summarize_consensus(result: ConsensusResult) -> dict[str, Any]:
    """The JSON summary of a consensus run (common keys as :func:`sim.summary.summarize`)."""
    sc = result.scenario
    plant = sc.plant
    x_f = result.x[-1]
    pos_err = [float(np.linalg.norm(x_f[i + 1, :3] - x_f[0, :3])) for i in range(len(result.names))]
    vel_err = [float(np.linalg.norm(x_f[i + 1, 3:] - x_f[0, 3:])) for i in range(len(result.names))]
    step_us = np.array([r.step_ns for recs in result.records for r in recs], dtype=float) / 1e3
    guards: dict[str, int] = {}
    for recs in result.records:
        for r in recs:
            guards[r.step.guard] = guards.get(r.step.guard, 0) + 1
    return {
        "scenario": sc["scenario"],
        "controller": sc["controller"],
        "n_terms": int(sc["n_terms"]),
        "cycles": int(result.u.shape[0]),
        "dt": sc.dt_ns / 1e9,
        "tf": sc.tf_ns / 1e9,
        "followers": list(result.names),
        "cost": result.cost,
        "cost_terms": result.cost_terms,
        "cost_docking": result.cost_docking,
        "docking": {"position_error": pos_err, "velocity_error": vel_err,
                    "position_error_km": [e * result.length_km for e in pos_err]},
        "final_state": {name: dict(zip(plant.state_names, x_f[i + 1].tolist()))
                        for i, name in enumerate(result.names)},
        "u0": result.u[0].tolist(),
        "u_max_abs": np.max(np.abs(result.u), axis=(0, 2)).tolist(),
        "timing": {"median_us": float(np.median(step_us)), "p99_us": float(np.percentile(step_us, 99)),
                   "max_us": float(np.max(step_us)), "run_wall_s": result.wall_s,
                   "slips": int(result.extra.get("slips", 0)),
                   "budget_us": result.extra.get("budget_us"),
                   "pacing": "fast"},
        "guard": dict(sorted(guards.items())),
        "gain_table": {"hash": result.table_hash,
                       "unusable_cycles": int(result.table_meta.get("unusable_cycles", 0))},
        "faults": result.extra.get("faults", []),
        "fault_events": [{"cycle": c, "t": t / 1e9, "detail": d}
                         for c, t, d in result.extra.get("fault_events", [])],
        "events": dict(sorted(Counter(r.event for recs in result.records for r in recs).items())),
        "log": result.extra.get("log", {}),
        "config": sc.values,
    }


def format_consensus_text(summary: dict[str, Any]) -> str:
    """A readable table of :func:`summarize_consensus`'s output."""
    import io

    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"thetad run: {summary['scenario']} / {summary['controller']} "
                        f"({summary['cycles']} cycles x {summary['dt']:g} TU)", title_justify="left")
    for col in ("follower", "cost J (eq. 4.6)", "J on docking error", "position error",
                "position error km", "velocity error", "max |u|"):
        table.add_column(col, justify="right")
    d = summary["docking"]
    for i, name in enumerate(summary["followers"]):
        table.add_row(name, f"{summary['cost'][i]:.6g}", f"{summary['cost_docking'][i]:.6g}",
                      f"{d['position_error'][i]:.3g}", f"{d['position_error_km'][i]:.3g}",
                      f"{d['velocity_error'][i]:.3g}", f"{summary['u_max_abs'][i]:.4g}")
    t = summary["timing"]
    buf = io.StringIO()
    console = Console(file=buf, width=120, no_color=True, highlight=False)
    console.print(table)
    console.print(f"step time median {t['median_us']:.1f} us, p99 {t['p99_us']:.1f} us; "
                  f"run {t['run_wall_s']:.2f} s wall; guard {summary['guard']}")
    return buf.getvalue().rstrip("\n")

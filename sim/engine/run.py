"""One run of a scenario: flight software against its truth, through the one cycle engine.

Per cycle k (t_k = k·dt, integer ns): the sensor turns the truth state into a
:class:`~fsw.interfaces.SensorFrame`; the flight software returns an
:class:`~fsw.interfaces.ActuatorCommand`; the truth integrates over [t_k, t_k+1] with the command
held (:mod:`sim.engine.loop`). The flight software boots from the gain-table file the design step
wrote; it never sees the truth object. Single-vehicle and formation (consensus) runs both go
through :func:`execute`; :func:`run_scenario` and :func:`sim.engine.formation_run.run_consensus`
shape its result.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from config.assembly import build_flight
from config.plan import RunPlan, plan_of
from config.scenario import Scenario
from fsw.executive.budget import BudgetCounters, BudgetEvent
from fsw.errors import ConfigError
from fsw.executive.flight_executive import TelemetrySample
from fsw.estimation.base import estimate_names
from fsw.gains.table import GainTable
from fsw.plant import FrameModel
from fsw.executive.modes import ModeChange
from fsw.executive.segment import FlightSegment
from sim.engine.boot import boot_table, design_table, initial_state
from sim.engine.costs import cost_terms_of
from sim.engine.estimation_error import (estimation_summary, filter_table_summary,
                                         nees_per_cycle)
from sim.engine.links import DirectLink, ThreadLockstep
from sim.engine.loop import LoopRun, TruthDiverged, VehicleModels, first_divergence, run_loop
from sim.engine.observers import RunContext, build_observers, prepare_observers
from sim.engine.pacing import Pacer
from sim.engine.vehicles import vehicles_of
from sim.environment.faults import FaultPlan
from telemetry.run_end import ending_of
from telemetry.signals import deferred, install, restore

@dataclass
class RunResult:
    """Everything one run produced, as arrays over cycles.

    Attributes
    ----------
    scenario : Scenario
    table_hash : str
        Content hash of the gain table the flight software booted from.
    t_ns : (N+1,) int64
        Cycle times, nanoseconds (the last is tf).
    x : (N+1, n_meas)
        What the sensor measured, noise-free (the flight-model state for most plants), at each
        cycle start and at the end.
    x_final : (n,)
        The flight-model state at the end (touchdown for the RLV), for the terminal cost.
    u : (N, m)
        Commands (as the flight software issued them).
    u_applied : (N, m)
        Inputs the truth integrated (after the actuator model).
    contributions : (N, n_terms, m)
        Per-term shares of each command.
    terms_used : (N,) int
    guard : list of str
        Guard code of each cycle.
    events : list of str
        Flight-software event code of each cycle.
    step_ns : (N,) int64
        Measured control-step time per cycle.
    state_cost, control_cost, terminal_cost : float
        ½∫xᵀQx dt, ½∫uᵀRu dt, ½ x(tf)ᵀ S_f x(tf).
    """

    scenario: Scenario
    table_hash: str
    table_meta: dict
    t_ns: np.ndarray
    x: np.ndarray
    u: np.ndarray
    contributions: np.ndarray
    terms_used: np.ndarray
    guard: list[str]
    events: list[str]
    step_ns: np.ndarray
    state_cost: float
    control_cost: float
    terminal_cost: float
    lyap_cond_max: float
    budget_ns: int = 0
    budget_counters: BudgetCounters | None = None
    budget_events: list[BudgetEvent] | None = None
    terms_planned: np.ndarray | None = None
    u_applied: np.ndarray | None = None
    pacing: str = "fast"
    pacing_stats: dict = field(default_factory=dict)
    mode_changes: list[ModeChange] = field(default_factory=list)
    telemetry: Sequence[TelemetrySample] = ()     # the TelemetryLog
    truth_substeps: int = 1
    period_ns: int = 0
    truth_state: np.ndarray | None = None
    truth_state_names: tuple[str, ...] = ()
    truth_state_units: tuple[str, ...] = ()
    schedule: np.ndarray | None = None
    outcome: dict = field(default_factory=dict)
    x_final: np.ndarray | None = None
    log: dict = field(default_factory=dict)
    faults: list[dict] = field(default_factory=list)
    fault_events: list[tuple[int, int, str]] = field(default_factory=list)
    loop_wall_s: float = 0.0
    design_s: float | None = None
    outcome_kind: str = "final_state"
    truth_path: str = "numpy"
    #: which executive tick ran: "numba" (the compiled tick, fsw/executive/compiled_tick.py) or "numpy"
    tick_path: str = "numpy"
    #: why the readable tick ran (None: the compiled tick ran)
    tick_reason: str | None = None
    gains_path: str = ""
    #: the estimator's error and consistency (sim/engine/estimation_error.py; empty: none)
    estimation: dict = field(default_factory=dict)
    #: whether the gain table was the design cache's (nothing designed)
    design_cached: bool = False
    #: the estimator's NEES at every cycle (None: no estimator; a campaign's consistency test)
    nees: np.ndarray | None = None

    @property
    def cost(self) -> float:
        """J = ½ x(tf)ᵀ S_f x(tf) + ½ ∫ (xᵀ Q x + uᵀ R u) dt."""
        return self.terminal_cost + self.state_cost + self.control_cost


def design_for(scenario: Scenario) -> GainTable:
    """The scenario's gain table, designed offline (its plan resolved, its initial state
    resolved, :func:`sim.engine.boot.design_table`): for studies, benches and ``thetad design``."""
    plan = plan_of(scenario)
    return design_table(plan, initial_state(plan))


@dataclass
class Execution:
    """What :func:`execute` ran: the loop's tracks, the flight segment (its executives hold the
    records), the truths, the faults and what each observer reported (``log``)."""

    plan: RunPlan
    table: GainTable
    loop: LoopRun
    segment: FlightSegment
    vehicles: list[VehicleModels]
    faults: FaultPlan
    log: dict[str, Any]
    #: Wall time of the gain-table design and save, s (None: booted from an existing table).
    design_s: float | None = None
    #: The gain-table file the flight software booted from.
    gains_path: str = ""
    #: Whether the design was the cache's (sim/engine/design_cache.py): nothing was designed.
    design_cached: bool = False

    @property
    def scenario(self) -> Scenario:
        """The scenario the run's plan was resolved from."""
        return self.plan.scenario


def execute(scenario: Scenario, gains_path: str | os.PathLike[str], design: bool = True,
            progress: Callable[[int, int], None] | None = None,
            outputs: Mapping[str, Mapping[str, Any]] | None = None,
            outcomes: Callable[[LoopRun, list[VehicleModels], RunPlan], dict] | None = None
            ) -> Execution:
    """Run a scenario through the engine: design (or load) the gain table, build the flight
    segment, the vehicles, the link (per ``pacing``) and the observers (per ``outputs``), run
    the cycles, publish the flight software's events and the ``outcomes(loop, vehicles, plan)``
    (by vehicle), and close everything. The scenario is resolved into the run's plan once
    (:func:`config.plan.plan_of`); everything after reads the plan. While it runs (in the main thread), SIGINT and SIGTERM raise
    (:func:`telemetry.signals.install`; the caller's handlers are put back at the end) and are
    held while the logs close, so an interrupted run's logs are whole and say so.

    Raises
    ------
    ConfigError
        Bad configuration (before the run starts: nothing is opened).
    LockstepTimeout
        In lockstep pacing, when the flight side does not answer in time (the run is aborted).
    """
    outputs = dict(outputs or {})
    plan = plan_of(scenario)               # every key checked, the clock resolved: once
    clock = plan.clock
    prepare_observers(outputs, plan)       # what takes long to start, before the design
    vehicles = vehicles_of(plan)           # the truth side's keys checked before the design
    booted = boot_table(plan, gains_path, design)
    table = booted.table
    segment = build_flight(plan, table)
    cfg = plan.cfg
    pacer = Pacer(cfg.pacing, clock.period_ns, float(cfg.accel), float(cfg.late_fraction),
                  clock.cycles)
    faults = FaultPlan(cfg.faults, plan.measured_size,
                       None if segment.controlled == (None,) else list(segment.controlled))
    executives = segment.executives
    ctx = RunContext.of(plan, table, gains_path, vehicles, outputs,
                        executives[segment.controlled[0]].tick_path,
                        {v: executives[v].records for v in segment.controlled},
                        {v: executives[v].fsw.estimates for v in segment.controlled
                         if executives[v].fsw.estimator is not None})
    observers = build_observers(ctx)       # every check before the first file, socket or thread
    link = (ThreadLockstep(segment, float(cfg.lockstep_timeout_s))
            if cfg.pacing == "lockstep" else DirectLink(segment))
    log: dict[str, Any] = {}
    handlers = install()                   # SIGINT, SIGTERM raise; closes hold them (restored)
    try:
        loop = run_loop(vehicles, link, clock.period_ns, clock.cycles, faults, pacer, observers,
                        progress)
        diverged = first_divergence(loop)
        if diverged is not None:
            vehicle, cycle, t_ns = diverged
            who = f"{vehicle}'s " if vehicle is not None else ""
            raise TruthDiverged(f"the truth diverged: {who}state is not finite from cycle {cycle} "
                                f"(t = {t_ns / 1e9:g} s) on; the run's numbers mean nothing past "
                                f"it (the log holds every cycle)")
        for vehicle in segment.controlled:
            for cycle, t_ns, kind, detail in segment.executives[vehicle].events():
                for obs in observers:
                    obs.on_event(cycle, t_ns, kind, detail, vehicle)
        by_vehicle = outcomes(loop, vehicles, plan) if outcomes is not None else {}
        with deferred():                   # an interrupt now waits until the logs are whole
            for obs in observers:
                log.update(obs.finish(loop, by_vehicle))
    except BaseException as exc:           # the run stopped early: the logs say how
        record = ending_of(exc)
        for obs in observers:
            stop = getattr(obs, "on_stop", None)
            if stop is not None:
                stop(record)
        raise
    finally:
        with deferred():              # every observer closed, whatever one of them raises
            with contextlib.ExitStack() as closing:
                closing.callback(restore, handlers)
                for obs in reversed(observers):
                    closing.callback(obs.close)
                closing.callback(link.close)
    return Execution(plan, table, loop, segment, vehicles, faults, log, booted.design_s,
                     str(gains_path), booted.cached)


def _single_outcome(scenario: Scenario):
    """The one vehicle's outcome as the log records it: the truth's outcome, J and its parts,
    and the final flight-model state (what ``inspect`` and ``compare`` print)."""
    names = scenario.plant.state_names

    def outcome(loop: LoopRun, vehicles: list[VehicleModels], plan: RunPlan) -> dict:
        truth = vehicles[0].truth
        costs = cost_terms_of(truth, plan.weights.S_f)
        return {None: {**truth.outcome(), "state_cost": truth.state_cost,
                       "control_cost": truth.control_cost, "terminal_cost": costs.terminal,
                       "cost": costs.terminal + costs.state + costs.control,
                       "final_state": dict(zip(names, map(float, truth.terminal_state()))),
                       "timing": {"pacing": plan.cfg.pacing, **loop.pacing_stats}}}
    return outcome


def run_scenario(scenario: Scenario, gains_path: str | os.PathLike[str],
                 design: bool = True,
                 progress: Callable[[int, int], None] | None = None,
                 log_path: str | os.PathLike[str] | None = None,
                 flush_every: int = 100,
                 mavlink_tlog: str | os.PathLike[str] | None = None,
                 mavlink: str | None = None,
                 rerun_connect: str | None = None,
                 rerun_every: int = 1,
                 rrd_path: str | os.PathLike[str] | None = None,
                 outputs: Mapping[str, Mapping[str, Any]] | None = None,
                 log_writer: str = "auto") -> RunResult:
    """Run one single-vehicle scenario end to end.

    Parameters
    ----------
    scenario : Scenario
    gains_path : path-like
        Where the gain table is written (``design=True``) or read from (``design=False``).
        The flight software always boots from this file.
    design : bool
        Design the table and write it first.
    progress : callable, optional
        Called as ``progress(done_cycles, total_cycles)`` now and then.
    log_path : path-like, optional
        Write every cycle to this MCAP file (flushed every ``flush_every`` cycles).
    log_writer : {"auto", "process", "inline"}
        Who writes the log: a log-writer process on the other core, or this thread
        (:mod:`telemetry.log_writer`); ``auto``: the process for runs of 2000 rows (cycles ×
        vehicles) or more, and for any run when a writer whose start is paid waits (one started
        before the design that has said it is ready, or one that wrote an earlier log of this
        process). The file's bytes are the same (with an estimator, the same messages).
    mavlink_tlog : path-like, optional
        Frame every command as MAVLink 2 HIL_ACTUATOR_CONTROLS into this .tlog.
    mavlink : str, optional
        The same onto ``"tlog:PATH"`` or ``"udp:HOST:PORT"`` (non-blocking; drops counted).
    rerun_connect : str, optional
        Stream every ``rerun_every``-th cycle live to the Rerun viewer at this gRPC URL, from a
        background thread (rows it cannot take are dropped and counted, never waited for).
    rrd_path : path-like, optional
        Save a Rerun recording of the run.

    outputs : mapping, optional
        The observers to attach (:mod:`sim.engine.observers`); the keyword arguments above are
        a shorthand for it (:func:`outputs_of`).

    Raises
    ------
    ConfigError
        Bad configuration (before the run starts).
    LockstepTimeout
        In lockstep pacing, when the flight side does not answer in time (the run is aborted).
    """
    if mavlink_tlog is not None:
        mavlink = f"tlog:{mavlink_tlog}"
    if outputs is None:
        outputs = outputs_of(log_path, flush_every, mavlink, rerun_connect, rerun_every, rrd_path,
                             log_writer)
    run = execute(scenario, gains_path, design, progress, outputs, _single_outcome(scenario))
    return result_of(run)


def _model_truth(plan: RunPlan, track, loop: LoopRun) -> np.ndarray:
    """The truth's flight-model state at each cycle: its noise-free measurement, or for a frame
    model (J2) that measurement's flight-model state (:meth:`model_state`)."""
    measured = np.asarray(track.x)[:loop.cycles]
    model_state = getattr(plan.plant, "model_state", None)
    if not isinstance(plan.plant, FrameModel) or model_state is None:
        return measured
    t_s = np.asarray(track.t_ns)[:loop.cycles] * 1e-9
    return np.array([model_state(m, t) for m, t in zip(measured, t_s)])


def outputs_of(log_path=None, flush_every: int = 100, mavlink: str | None = None,
               rerun_connect: str | None = None, rerun_every: int = 1,
               rrd_path=None, log_writer: str = "auto") -> dict[str, dict[str, Any]]:
    """The observers' configuration for these outputs (None: not attached)."""
    if isinstance(rerun_every, bool) or not isinstance(rerun_every, int) or rerun_every < 1:
        raise ConfigError(f"rerun decimation {rerun_every}: expected an integer >= 1")
    outputs: dict[str, dict[str, Any]] = {}
    if log_path is not None:
        outputs["mcap"] = {"path": log_path, "flush_every": flush_every, "writer": log_writer}
    if mavlink is not None:
        outputs["mavlink"] = {"target": mavlink}
    if rerun_connect is not None:
        outputs["rerun_live"] = {"url": rerun_connect, "every": rerun_every}
    if rrd_path is not None:
        outputs["rrd"] = {"path": rrd_path}
    return outputs


def result_of(run: Execution) -> RunResult:
    """The :class:`RunResult` of a single-vehicle execution."""
    plan, table, loop = run.plan, run.table, run.loop
    scenario = plan.scenario
    executive = run.segment.executives[None]
    budget = executive.fsw.budget
    truth = run.vehicles[0].truth
    track = loop.tracks[None]
    records = executive.records
    costs = cost_terms_of(truth, plan.weights.S_f)
    finite_cond = table.lyap_cond[np.isfinite(table.lyap_cond)]
    nees = model_truth = None
    if plan.navigation is not None:
        model_truth = _model_truth(plan, track, loop)
        nees = nees_per_cycle(executive.fsw.estimates, model_truth)
    return RunResult(
        scenario=scenario, table_hash=table.content_hash, table_meta=dict(table.meta),
        t_ns=np.asarray(track.t_ns, dtype=np.int64), x=np.asarray(track.x),
        u=records.column("u"), contributions=records.column("contributions"),
        terms_used=records.column("terms_used"),
        guard=records.column("guard"), events=records.column("event"),
        step_ns=records.column("step_ns"),
        state_cost=costs.state, control_cost=costs.control, terminal_cost=costs.terminal,
        lyap_cond_max=float(finite_cond.max()) if finite_cond.size else float("inf"),
        budget_ns=budget.budget_ns, budget_counters=budget.counters, budget_events=budget.events,
        terms_planned=records.column("terms_planned"),
        u_applied=np.asarray(track.u_applied), pacing=scenario.cfg.pacing,
        pacing_stats={**loop.pacing_stats, **loop.link_stats},
        mode_changes=list(executive.modes.changes), telemetry=executive.telemetry,
        truth_substeps=plan.clock.truth_substeps, period_ns=loop.period_ns,
        truth_state=np.asarray(track.truth_state),
        truth_state_names=tuple(truth.state_names), truth_state_units=tuple(truth.state_units),
        schedule=np.asarray(track.schedule[:loop.cycles]),
        outcome=truth.outcome(), outcome_kind=truth.OUTCOME, truth_path=truth.path,
        tick_path=executive.tick_path, tick_reason=executive.tick_reason,
        x_final=np.asarray(truth.terminal_state()),
        faults=run.faults.summary(), fault_events=run.faults.events, log=run.log,
        loop_wall_s=loop.wall_s, design_s=run.design_s, gains_path=run.gains_path,
        design_cached=run.design_cached,
        estimation={} if nees is None else {**estimation_summary(
            scenario.cfg.estimator, executive.fsw.estimates, model_truth,
            scenario.plant.state_names,
            estimate_names((), scenario.plant.control_names, plan.navigation), nees),
            **filter_table_summary(executive.fsw.estimator)},
        nees=nees)

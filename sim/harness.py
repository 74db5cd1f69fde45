"""The harness: runs flight software against a truth simulator through a narrow interface.

Per cycle k (t_k = k·dt, integer ns): the sensor turns the truth state into a
:class:`~fsw.interfaces.SensorFrame`; the flight software returns an
:class:`~fsw.interfaces.ActuatorCommand`; the truth integrates over [t_k, t_k+1] with the command
held. The flight software boots from the gain-table file the design step wrote; it never sees
the truth object.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Callable

import numpy as np

from fsw.budget import BudgetCounters, BudgetEvent, CycleBudget
from fsw.errors import ConfigError
from fsw.executive import FlightExecutive, TelemetrySample
from fsw.flight_software import FlightSoftware
from fsw.gains import table as gain_table
from fsw.gains.design import DesignInputs, design_gain_table
from fsw.gains.table import GainTable
from fsw.interfaces import SensorFrame
from fsw.laws.thetad import ThetaDSettings
from fsw.modes import ModeChange
from fsw.plant import constant_split, evaluate_checked
from fsw.weights import Weights
from sim.scenario import Scenario
from sim.actuators import ActuatorModel
from sim.faults import FaultPlan
from sim.telemetry_publisher import CyclePublisher
from telemetry.mavlink_commands import CommandFramer
from telemetry.mcap_sink import McapSink
from sim.lockstep import ThreadLockstep
from sim.pacing import Pacer
from sim.sensors import SensorModel
from sim.truth import truth_class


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
    telemetry: list[TelemetrySample] = field(default_factory=list)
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

    @property
    def cost(self) -> float:
        """J = ½ x(tf)ᵀ S_f x(tf) + ½ ∫ (xᵀ Q x + uᵀ R u) dt."""
        return self.terminal_cost + self.state_cost + self.control_cost


def weights_of(scenario: Scenario) -> Weights:
    """The validated cost weights of a scenario."""
    p = scenario.plant
    return Weights.from_config(scenario["Q"], scenario["R"], scenario["S_f"], p.n, p.m)


def make_truth(scenario: Scenario, substeps: int | None = None):
    """The scenario's truth model, built from its configuration."""
    w = weights_of(scenario)
    return truth_class(scenario["truth"]).from_scenario(
        scenario.plant, scenario.x0, float(scenario["tf"]),
        truth_substeps_of(scenario) if substeps is None else substeps, w.Q, w.R,
        scenario["truth_params"])


def initial_state(scenario: Scenario) -> np.ndarray:
    """x0 of the flight model: the configured one, or (``x0 = "measured"``) the plant's state for
    the truth's first, noise-free measurement (what Algorithm 1's x_initial is at t0)."""
    if scenario.x0 is not None:
        return scenario.x0
    measured, schedule = make_truth(scenario, substeps=1).measurement()
    return np.asarray(scenario.plant.prepare(SensorFrame(0, measured, True, schedule)), dtype=float)


def design_inputs_of(scenario: Scenario) -> DesignInputs:
    """The gain-table design inputs of a scenario (constant split per its ``split`` key)."""
    plant = scenario.plant
    x0 = initial_state(scenario)
    evaluate_checked(plant, x0)
    if scenario["split"] == "declared":
        a0, g0 = constant_split(plant, x0)
    else:
        _, a0, g0 = evaluate_checked(plant, x0)
    return DesignInputs(
        plant_name=plant.name, plant_params=dict(plant.p), a0=a0, g0=g0,
        weights=weights_of(scenario), dt_ns=scenario.dt_ns, tf_ns=scenario.tf_ns,
        n_terms=scenario["n_terms"], d_terms=scenario["d_terms"], d_k=scenario["d_k"],
        d_l=float(scenario["d_l"]), cond_max=float(scenario["cond_max"]),
        kappa_max=float(scenario["kappa_max"]), ill_conditioned=scenario["ill_conditioned"],
        schedule=tuple(plant.schedule))


def design_for(scenario: Scenario) -> GainTable:
    """Design the scenario's gain table (offline)."""
    return design_gain_table(design_inputs_of(scenario))


def settings_of(scenario: Scenario) -> ThetaDSettings:
    """Online θ-D settings of a scenario."""
    return ThetaDSettings(n_terms=scenario["n_terms"], theta=float(scenario["theta"]),
                          guard=scenario["guard"], kernel=scenario["kernel"],
                          guard_measure=scenario["guard_measure"], unusable=scenario["unusable"])


def flight_period_ns(scenario: Scenario) -> int:
    """The flight cycle period, integer ns: 1/``rate``, or the table's dt for time-scheduled
    plants without a rate (then the two must agree)."""
    rate = scenario["rate"]
    time_scheduled = scenario.plant.schedule[0] == "t"
    if rate == 0:
        if not time_scheduled:
            raise ConfigError(f"key 'rate': the plant '{scenario.plant.name}' is scheduled on "
                              f"{scenario.plant.schedule[0]}; give the flight rate (--rate HZ)")
        return scenario.dt_ns
    period = Fraction(10**9) / Fraction(str(rate))
    if period.denominator != 1:
        raise ConfigError(f"key 'rate': {rate} Hz has a period of {float(period)} ns, not a whole "
                          f"number of nanoseconds")
    if time_scheduled and int(period) != scenario.dt_ns:
        raise ConfigError(f"key 'rate': {rate} Hz does not match dt = {scenario['dt']} s of the "
                          f"time-scheduled gain table")
    return int(period)


def max_cycles_of(scenario: Scenario, period_ns: int) -> int:
    """Cycles to run at most: tf/dt for time-scheduled plants, else ``t_max``/period."""
    if scenario.plant.schedule[0] == "t":
        return scenario.tf_ns // period_ns
    if scenario["t_max"] == 0:
        raise ConfigError(f"key 't_max': the plant '{scenario.plant.name}' is scheduled on "
                          f"{scenario.plant.schedule[0]}; give the longest run time in seconds")
    return int(np.ceil(scenario["t_max"] * 1e9 / period_ns))


def truth_substeps_of(scenario: Scenario) -> int:
    """RK4 steps of the truth per flight cycle: ``truth_rate`` / flight rate when a truth rate is
    given (it must be an integer multiple of the flight rate), else ``truth_substeps``."""
    rate = scenario["truth_rate"]
    if rate == 0:
        return int(scenario["truth_substeps"])
    ratio = Fraction(str(rate)) * Fraction(flight_period_ns(scenario), 10**9)
    if ratio.denominator != 1 or ratio < 1:
        raise ConfigError(f"key 'truth_rate': {rate} Hz is not an integer multiple of the flight "
                          f"rate {1e9 / flight_period_ns(scenario):g} Hz")
    return int(ratio)


def _optional_rate(scenario: Scenario, key: str) -> float | None:
    return None if scenario[key] == 0 else float(scenario[key])


def run_metadata(scenario: Scenario, table: GainTable) -> dict[str, dict[str, str]]:
    """MCAP metadata records of a run: configuration, gain table, versions, seeds, command line."""
    import json
    import subprocess
    import sys

    import fsw

    try:
        revision = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                                  cwd=Path(__file__).resolve().parent, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        revision = ""
    from telemetry.jsonsafe import dumps
    return {
        "run": {"scenario": scenario["scenario"], "controller": scenario["controller"],
                "source": scenario.source,
                "config": dumps(scenario.values, sort_keys=True),
                "gain_table_hash": table.content_hash,
                "gain_table_meta": json.dumps(table.meta, sort_keys=True),
                "package_version": fsw.__version__, "source_revision": revision or "unknown",
                "command_line": " ".join(sys.argv),
                "sensor_seed": str(scenario["sensor"].get("seed", 0))},
    }


def load_table_for(scenario: Scenario, gains_path: str | os.PathLike[str]) -> GainTable:
    """Load the gain table the flight software boots from; its grid must be the scenario's."""
    table = gain_table.load(Path(gains_path))
    if table.dt_ns != scenario.dt_ns or table.tf_ns != scenario.tf_ns:
        raise ConfigError(f"gain table '{gains_path}': grid dt={table.dt_ns}, tf={table.tf_ns} "
                          f"(nano-units) does not match the scenario's dt={scenario.dt_ns}, "
                          f"tf={scenario.tf_ns}")
    return table


def build_executive(scenario: Scenario, table: GainTable) -> FlightExecutive:
    """The flight side of a run: flight software (law, budget) under its executive, built from
    the scenario's configuration and the loaded gain table. Used in-process and by ``hil-fsw``."""
    period_ns = flight_period_ns(scenario)
    budget = CycleBudget(scenario.budget_ns_for(period_ns), scenario["overrun"])
    fsw = FlightSoftware(scenario.plant, table, scenario["controller"], settings_of(scenario),
                         budget=budget)
    try:
        return FlightExecutive(fsw, _optional_rate(scenario, "telemetry_rate"),
                               _optional_rate(scenario, "mode_rate"),
                               scenario["safe_after_invalid"], period_ns=period_ns)
    except ConfigError as exc:             # name the scenario key behind the rate group
        text = str(exc).removeprefix("scheduler: ")
        key = ("telemetry_rate" if "'telemetry'" in text else
               "mode_rate" if "'modes'" in text else None)
        if key is None:
            raise
        raise ConfigError(f"key '{key}': {text}") from None


def run_scenario(scenario: Scenario, gains_path: str | os.PathLike[str],
                 design: bool = True,
                 progress: Callable[[int, int], None] | None = None,
                 log_path: str | os.PathLike[str] | None = None,
                 flush_every: int = 100,
                 mavlink_tlog: str | os.PathLike[str] | None = None,
                 mavlink: str | None = None,
                 rerun_connect: str | None = None,
                 rerun_every: int = 1) -> RunResult:
    """Run one scenario end to end.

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
    mavlink_tlog : path-like, optional
        Frame every command as MAVLink 2 HIL_ACTUATOR_CONTROLS into this .tlog.
    mavlink : str, optional
        The same onto ``"tlog:PATH"`` or ``"udp:HOST:PORT"`` (non-blocking; drops counted).
    rerun_connect : str, optional
        Stream every ``rerun_every``-th cycle live to the Rerun viewer at this gRPC URL, from a
        background thread (rows it cannot take are dropped and counted, never waited for).

    Raises
    ------
    ConfigError
        Bad configuration (before the run starts).
    LockstepTimeout
        In lockstep pacing, when the flight side does not answer in time (the run is aborted).
    """
    plant = scenario.plant
    period_ns = flight_period_ns(scenario)
    substeps = truth_substeps_of(scenario)
    if design:
        gain_table.save(design_for(scenario), gains_path)
    table = load_table_for(scenario, gains_path)
    executive = build_executive(scenario, table)
    budget = executive.fsw.budget
    w = weights_of(scenario)
    truth = make_truth(scenario, substeps)
    sensor = SensorModel.from_config(plant.measurement_size or plant.n, scenario["sensor"])
    actuator = ActuatorModel.from_config(plant.m, scenario["actuator"])
    max_cycles = max_cycles_of(scenario, period_ns)
    pacer = Pacer(scenario["pacing"], period_ns, float(scenario["accel"]),
                  float(scenario["late_fraction"]), max_cycles)
    link = (ThreadLockstep(executive, float(scenario["lockstep_timeout_s"]))
            if scenario["pacing"] == "lockstep" else None)

    faults = FaultPlan(scenario["faults"], plant.measurement_size or plant.n)
    if rerun_every < 1:                 # every check before the first file, socket or thread
        raise ConfigError(f"rerun decimation {rerun_every}: expected an integer >= 1")
    if mavlink_tlog is not None:
        mavlink = f"tlog:{mavlink_tlog}"
    framer = None
    if mavlink is not None:
        try:
            framer = CommandFramer.open(mavlink, lockstep=scenario["pacing"] == "lockstep")
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
    live = None
    if rerun_connect is not None:
        from sim.recording import layout_for, model_names_of, row_of
        from telemetry.rerun_sink import LiveStream

        model_names = model_names_of(plant, tuple(truth.state_names))
        live = LiveStream(rerun_connect, layout_for(truth.state_names, plant.control_names,
                                                    model_names), every=rerun_every,
                          recording_id=table.content_hash[:16])
    sink = publisher = None
    if log_path is not None:
        sink = McapSink(log_path, run_metadata(scenario, table), flush_every)
        sink.attach("gains.npz", Path(gains_path).read_bytes())
        publisher = CyclePublisher(
            sink, plant.state_names, tuple(truth.state_names),
            tuple(getattr(plant, "measurement_names", None) or plant.state_names),
            plant.control_names, getattr(truth, "frame", "plant"), budget.budget_ns)
    t_ns: list[int] = []
    xs: list[np.ndarray] = []
    truth_states: list[np.ndarray] = []
    schedules: list[float] = []
    u_applied: list[np.ndarray] = []
    every = max(1, max_cycles // 200)
    pacer.start()
    k = 0
    try:
        while k < max_cycles and not truth.done:
            pacer.wait(k)
            x_meas, schedule = truth.measurement()
            t_k = k * period_ns
            t_ns.append(t_k)
            xs.append(x_meas)
            truth_states.append(truth.state)
            schedules.append(np.nan if schedule is None else schedule)
            for detail in faults.transitions(k, t_k):
                if publisher is not None:
                    publisher.event(k, t_k, "fault", detail)
            frame = faults.sensor(sensor.measure(t_k, x_meas, schedule))
            executive.fsw.injected_load_ns = faults.load_ns(t_k)
            command = executive.tick(frame) if link is None else link.exchange(frame, k)
            if framer is not None:
                framer.command(t_k, command.u)
            u_k = faults.actuator(t_k, actuator.apply(command.u, period_ns),
                                  u_applied[-1] if u_applied else np.zeros(plant.m))
            u_applied.append(u_k)
            truth.propagate(u_k, period_ns)
            if publisher is not None:
                publisher.cycle(k, t_k, truth_states[-1], frame, command, u_k,
                                executive.records[-1], truth.state_cost, truth.control_cost)
            if live is not None:
                live.offer(k, t_k, row_of(truth_states[-1], command.u, executive.records[-1].step_ns,
                                          x_meas, len(model_names)))
            faults.after_cycle(k)
            k += 1
            if progress is not None and (k % every == 0 or truth.done or k == max_cycles):
                progress(k, max_cycles)
        if publisher is not None:
            for e in budget.events:
                publisher.event(e.cycle, e.cycle * period_ns, e.kind, e.detail)
            for c in executive.modes.changes:
                publisher.event(c.cycle, c.t_ns, "mode", f"{c.old} -> {c.new}: {c.reason}")
            publisher.outcome(k, k * period_ns, {**truth.outcome(),
                                                 "state_cost": truth.state_cost,
                                                 "control_cost": truth.control_cost})
    finally:
        if link is not None:
            link.close()
        if sink is not None:
            sink.close()
        if framer is not None:
            framer.close()
        live_stats = live.close() if live is not None else None
    x_f = truth.terminal_state()
    t_ns.append(k * period_ns)
    xs.append(truth.measurement()[0])
    truth_states.append(truth.state)
    records = executive.records
    finite_cond = table.lyap_cond[np.isfinite(table.lyap_cond)]
    pacing_stats = {**pacer.stats(k), **(link.stats() if link is not None else {})}
    return RunResult(
        scenario=scenario, table_hash=table.content_hash, table_meta=dict(table.meta),
        t_ns=np.asarray(t_ns, dtype=np.int64), x=np.asarray(xs),
        u=np.array([r.step.u for r in records]),
        contributions=np.array([r.step.contributions for r in records]),
        terms_used=np.array([r.step.terms_used for r in records], dtype=np.int64),
        guard=[r.step.guard for r in records], events=[r.event for r in records],
        step_ns=np.array([r.step_ns for r in records], dtype=np.int64),
        state_cost=truth.state_cost, control_cost=truth.control_cost,
        terminal_cost=0.5 * float(x_f @ w.S_f @ x_f),
        lyap_cond_max=float(finite_cond.max()) if finite_cond.size else float("inf"),
        budget_ns=budget.budget_ns, budget_counters=budget.counters, budget_events=budget.events,
        terms_planned=np.array([r.terms_planned for r in records], dtype=np.int64),
        u_applied=np.asarray(u_applied), pacing=scenario["pacing"], pacing_stats=pacing_stats,
        mode_changes=list(executive.modes.changes), telemetry=list(executive.telemetry),
        truth_substeps=substeps, period_ns=period_ns, truth_state=np.asarray(truth_states),
        truth_state_names=tuple(truth.state_names), truth_state_units=tuple(truth.state_units),
        schedule=np.asarray(schedules),
        outcome=truth.outcome(), x_final=np.asarray(x_f),
        faults=faults.summary(), fault_events=faults.events,
        log={**({"path": str(log_path), "messages": sink.messages,
                 "bytes": Path(log_path).stat().st_size} if sink is not None else {}),
             **({"mavlink": {"target": mavlink, "frames": framer.frames,
                             "dropped": framer.dropped}} if framer is not None else {}),
             **({"rerun_live": live_stats} if live_stats is not None else {})})

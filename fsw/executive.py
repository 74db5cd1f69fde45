"""The flight executive: the flight software's main loop, a scheduler with three rate groups.

Per base tick (one control period), in this fixed order:

1. ``modes`` (every ``mode_divisor`` ticks): the mode logic (:mod:`fsw.modes`) on the latest frame;
2. ``control`` (every tick): the control law on the latest frame, or the mode's command; the
   step time is measured from the tick's start to the command being ready, so it contains
   neither telemetry nor mode work of later groups;
3. ``telemetry`` (every ``telemetry_divisor`` ticks): a snapshot of the counters is published
   (appended to :attr:`FlightExecutive.telemetry`; sinks serialize it off the flight path).

Every cycle's record goes to :attr:`FlightExecutive.records` (a compact
:class:`~fsw.cycle_log.CycleLog`, no per-cycle objects kept); the latest one is also
:attr:`FlightExecutive.last_record`, what the engine's observers are handed.

The executive talks to the outside through two ports only: :meth:`tick` takes a sensor frame and
returns the actuator command.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from fsw import modes
from fsw.cycle_log import CycleLog, TelemetryLog
from fsw.flight_software import EVENT_NONE, CycleRecord, FlightSoftware, hold_step
from fsw.interfaces import ActuatorCommand, SensorFrame
from fsw.scheduler import Scheduler

EVENT_MODE_COMMAND = "mode_command"   # the mode (boot/safe/complete) set the command, law not run


@dataclass(frozen=True, slots=True)
class TelemetrySample:
    """Counters published by the telemetry rate group (fields in :class:`TelemetryLog`'s
    column order: the log appends them without building a sample)."""

    cycle: int
    t_ns: int
    mode: str
    cycles: int
    slips: int
    degraded_cycles: int
    max_step_ns: int
    last_step_ns: int
    cycles_since_slip: int


class FlightExecutive:
    """Scheduler-driven flight software.

    Parameters
    ----------
    fsw : FlightSoftware
        The flight software (law, gain table, budget).
    telemetry_rate_hz, mode_rate_hz : float or None
        Rates of the telemetry and mode groups (None: every tick); each must divide the
        control rate 10⁹/dt.
    safe_after_invalid : int
        Consecutive invalid frames before SAFE.
    period_ns : int, optional
        Control period (the base tick), ns; default the gain table's dt (time-scheduled plants).
    """

    def __init__(self, fsw: FlightSoftware, telemetry_rate_hz: float | None = None,
                 mode_rate_hz: float | None = None, safe_after_invalid: int = 10,
                 period_ns: int | None = None) -> None:
        self.fsw = fsw
        time_scheduled = fsw.table.meta.get("schedule", {}).get("variable", "t") == "t"
        self.modes = modes.ModeManager(fsw.table.tf_ns if time_scheduled else 2**62,
                                       safe_after_invalid)
        self.scheduler = Scheduler.from_tick(period_ns or fsw.table.dt_ns, {
            "modes": mode_rate_hz, "control": None, "telemetry": telemetry_rate_hz})
        self.scheduler.group("modes").add("mode_logic", self._modes_task)
        self.scheduler.group("control").add("control_law", self._control_task)
        self.scheduler.group("telemetry").add("publish_counters", self._telemetry_task)
        #: every cycle's record (a sequence of CycleRecord, kept in columns)
        self.records = CycleLog(fsw.law.n_terms, fsw.plant.m)
        #: the latest cycle's record (None before the first tick)
        self.last_record: CycleRecord | None = None
        #: the telemetry group's samples (a sequence of TelemetrySample, kept in columns)
        self.telemetry = TelemetryLog(TelemetrySample)
        self._frame: SensorFrame | None = None
        self._feedback: np.ndarray | None = None
        self._frame_event = EVENT_NONE
        self._command: ActuatorCommand | None = None
        self._tick_start_ns = 0
        self._last_u = np.zeros(fsw.plant.m)

    def tick(self, frame: SensorFrame, feedback: np.ndarray | None = None) -> ActuatorCommand:
        """Run one base tick on ``frame``; return the command for the next period. ``feedback``
        is what the law's gain multiplies (default the measured state; a consensus error for a
        cooperative follower)."""
        self._tick_start_ns = time.perf_counter_ns()
        self._frame = frame
        self._feedback = feedback
        self._frame_event = self.fsw.frame_event(frame)
        self.modes.observe_frame(self._frame_event == EVENT_NONE)
        self.scheduler.run_tick()
        assert self._command is not None
        return self._command

    def _modes_task(self, tick: int, _t_ns: int) -> None:
        frame = self._frame
        self.modes.update(tick, frame.t_ns, self.modes.invalid_streak == 0)

    def _control_task(self, tick: int, _t_ns: int) -> None:
        frame = self._frame
        if self.modes.mode == modes.ACTIVE:
            command, record = self.fsw.on_sensor(frame, cycle_start_ns=self._tick_start_ns,
                                                 cycle=tick, feedback=self._feedback,
                                                 event=self._frame_event)
        else:
            u = np.zeros(self.fsw.plant.m) if self.modes.mode in (modes.BOOT, modes.SAFE) \
                else self._last_u
            step = hold_step(u, self.fsw.law.n_terms)
            record = CycleRecord(tick, self.fsw.gain_cycle(frame), step,
                                 time.perf_counter_ns() - self._tick_start_ns, EVENT_MODE_COMMAND)
            command = ActuatorCommand(frame.t_ns, step.u, tick)
        self._last_u = command.u
        self._command = command
        self.last_record = record
        self.records.add(record)

    def _telemetry_task(self, tick: int, t_ns: int) -> None:
        budget = self.fsw.budget
        c = budget.counters if budget is not None else None
        if c is None:
            self.telemetry.append(tick, int(self._frame.t_ns), self.modes.mode, tick + 1,
                                  0, 0, 0, 0, 0)
            return
        self.telemetry.append(tick, int(self._frame.t_ns), self.modes.mode, c.cycles, c.slips,
                              c.degraded_cycles, c.max_ns, c.last_ns, c.cycles_since_slip)

    def events(self) -> list[tuple[int, int, str, str]]:
        """The run's flight-software events as (cycle, t_ns, kind, detail): the budget's (slip,
        degraded), then the mode changes (kind ``mode``). Every sink publishes these."""
        period = self.scheduler.base_tick_ns
        budget = self.fsw.budget.events if self.fsw.budget is not None else []
        return ([(e.cycle, e.cycle * period, e.kind, e.detail) for e in budget]
                + [(c.cycle, c.t_ns, "mode", f"{c.old} -> {c.new}: {c.reason}")
                   for c in self.modes.changes])

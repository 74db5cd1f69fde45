"""The flight executive: the flight software's main loop, a scheduler with three rate groups.

Per base tick (one control period), in this fixed order, after the frame's check and, with an
estimator on, its estimate (:meth:`FlightSoftware.navigate <fsw.executive.flight_software.
FlightSoftware.navigate>`: the groups see the estimate, not the raw frame):

1. ``modes`` (every ``divisor`` ticks of the mode group): the mode logic
   (:mod:`fsw.executive.modes`) on the latest frame;
2. ``control`` (every tick): the control law on the latest frame, or the mode's command; the
   step time is measured from the tick's start to the command being ready, so it contains
   neither telemetry nor mode work of later groups;
3. ``telemetry`` (every ``divisor`` ticks of the telemetry group): a snapshot of the counters is published
   (appended to :attr:`FlightExecutive.telemetry`; sinks serialize it off the flight path).

Every cycle's record goes to :attr:`FlightExecutive.records` (a compact
:class:`~fsw.executive.cycle_log.CycleLog`, no per-cycle objects kept); the latest one is also
:attr:`FlightExecutive.last_record`, what the engine's observers are handed.

The executive talks to the outside through two ports only: :meth:`tick` takes a sensor frame and
returns the actuator command.

Where the law steps with the frame's grid position in one compiled call (θ-D with the plant's
compiled A, B), a tick's work up to the command (the frame's classification, the mode logic, the
gain row, the law) is one compiled call (:mod:`fsw.executive.compiled_tick`, the twin of the groups' tasks
below, the same bits: tests/test_compiled_tick.py), and the cycle is recorded by the same code
as here; :attr:`FlightExecutive.tick_path` says which tick the executive runs ("numba" or
"numpy"; the compiled tick hands a frame whose vector is not of the plant's shape to the
readable one). Tasks
added to the scheduler's groups after the executive is built send every later tick down the
readable path, and so does a budget whose plan is not :class:`~fsw.executive.budget.CycleBudget`'s. The
flight software, its law and the mode manager (with its horizon and ``safe_after_invalid``) are
the executive's for its life: the compiled tick is bound to them when the executive is built.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from fsw.executive import compiled_tick, modes
from fsw.capabilities import Mirrors
from fsw.executive.cycle_log import CycleLog, TelemetryLog
from fsw.executive.rules import MODE_ACTIVE
from fsw.executive.flight_software import EVENT_NONE, FRAME_EVENTS, CycleRecord, FlightSoftware, hold_step
from fsw.interfaces import ActuatorCommand, SensorFrame
from fsw.executive.scheduler import Scheduler

EVENT_MODE_COMMAND = "mode_command"   # the mode (boot/safe/complete) set the command, law not run
_ACTIVE_CODE = MODE_ACTIVE   # the compiled tick's code of the active mode (fsw/executive/rules.py)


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
        #: the compiled tick (None: every tick takes the groups' tasks), valid while the
        #: scheduler's tasks are the executive's own (its revision when built)
        why = TASKS.why_not(self)
        self._compiled, self._tick_reason = ((None, why) if why is not None
                                             else compiled_tick.CompiledTick.of(self))
        self._revision = self.scheduler.revision
        self._telemetry_divisor = self.scheduler.group("telemetry").divisor

    @property
    def tick_path(self) -> str:
        """Which tick runs: "numba" (the compiled tick) or "numpy" (the groups' tasks)."""
        return ("numba" if self._compiled is not None
                and self.scheduler.revision == self._revision else "numpy")

    @property
    def tick_reason(self) -> str | None:
        """Why the groups' tasks run rather than the compiled tick (None: the compiled tick
        runs)."""
        if self._compiled is not None and self.scheduler.revision != self._revision:
            return "a task was added to the scheduler's groups"
        return self._tick_reason

    def tick(self, frame: SensorFrame, feedback: np.ndarray | None = None) -> ActuatorCommand:
        """Run one base tick on ``frame``; return the command for the next period. ``feedback``
        is what the law's gain multiplies (default the measured state; a consensus error for a
        cooperative follower)."""
        self._tick_start_ns = time.perf_counter_ns()
        if self._compiled is not None and self.scheduler.revision == self._revision:
            command = self._tick_compiled(frame, feedback)
            if command is not None:
                return command
        self._frame = frame
        self._feedback = feedback
        self._frame_event = self.fsw.frame_event(frame)
        if self.fsw.estimator is not None:      # the law flies on the estimate
            self._frame = self.fsw.navigate(frame, self._frame_event, self._last_u)
        self.modes.observe_frame(self._frame_event == EVENT_NONE)
        self.scheduler.run_tick()
        assert self._command is not None
        return self._command

    def _tick_compiled(self, frame: SensorFrame, feedback: np.ndarray | None
                       ) -> ActuatorCommand | None:
        """The tick with its work up to the command in one compiled call (module docstring);
        None when the compiled call does not take the frame (it changed nothing: the readable
        tick takes the frame, as it always has)."""
        tick, compiled = self.scheduler.tick, self._compiled
        placed = compiled(frame, feedback, tick)
        if placed is None:
            return None
        event, streak, mode, reason, k, planned, used, guard_code, finite = placed
        if mode == _ACTIVE_CODE:
            # the command first (the step's time is taken once it is ready), the mode logic's
            # bookkeeping after it
            command, record = self.fsw.on_compiled_step(
                frame, self._tick_start_ns, tick, k, FRAME_EVENTS[event], planned,
                used, guard_code, finite, compiled.prepared)
            self._keep_modes(frame, tick, streak, mode, reason)
        else:
            self._keep_modes(frame, tick, streak, mode, reason)
            command, record = self._mode_command(frame, tick, k)
        self._issue(command, record)
        if tick % self._telemetry_divisor == 0:
            self._telemetry_task(tick, tick * self.scheduler.base_tick_ns)
        self.scheduler.advance()
        return command

    def _keep_modes(self, frame: SensorFrame, tick: int, streak: int, mode: int,
                    reason: int) -> None:
        """What the compiled tick made of the frame for the mode logic, kept: the frame (the
        telemetry task reads its time), the invalid streak and a mode change (``mode``, the
        mode's code; ``reason``: the change's, 0 for none)."""
        self._frame = frame
        mode_logic = self.modes
        mode_logic.invalid_streak = streak
        if reason:
            mode_logic.change_to(tick, frame.t_ns, modes.MODES[mode], reason)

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
            command, record = self._mode_command(frame, tick, self.fsw.gain_cycle(frame))
        self._issue(command, record)

    def _mode_command(self, frame: SensorFrame, tick: int, k: int
                      ) -> tuple[ActuatorCommand, CycleRecord]:
        """The mode's command, the law not run: zero in boot and safe, the last one when the
        horizon is complete (``k``: the frame's gain row)."""
        u = np.zeros(self.fsw.plant.m) if self.modes.mode in (modes.BOOT, modes.SAFE) \
            else self._last_u
        step = hold_step(u, self.fsw.law.n_terms)
        record = CycleRecord(tick, k, step, time.perf_counter_ns() - self._tick_start_ns,
                             EVENT_MODE_COMMAND)
        return ActuatorCommand(frame.t_ns, step.u, tick), record

    def _issue(self, command: ActuatorCommand, record: CycleRecord) -> None:
        """The tick's command and record, kept."""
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


#: the groups' tasks the compiled tick does the work of (fsw/capabilities.py): a subclass that
#: redefines one runs the groups' tasks, and says so (:attr:`FlightExecutive.tick_reason`)
TASKS = Mirrors(FlightExecutive, ("_modes_task", "_control_task", "_telemetry_task"),
                "the compiled tick")

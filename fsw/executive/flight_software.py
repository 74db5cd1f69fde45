"""The flight-software step: a sensor frame in, an actuator command out, with per-cycle records.

The flight software boots from a gain-table file (:meth:`FlightSoftware.boot`), looks the gain
row up from the frame's time or its schedule value (:func:`fsw.executive.rules.grid_position`),
runs the selected law, and measures the control step from the cycle's start (the executive's
tick start, or ``cycle_start_ns``) to the command being ready (``perf_counter_ns``). An
invalid or stale frame, a non-finite command and an overrun under the ``hold`` policy keep the
last command; a command beyond the actuator's saturation is limited (``command_limit``); each
is reported in the cycle's record.
"""

from __future__ import annotations

from collections import deque

import math
import os
import time
from typing import NamedTuple

import numpy as np

from fsw.estimation.base import Estimate, Estimator
from fsw.executive.budget import CycleBudget
from fsw.gains import table as gain_table
from fsw.analysis.certificate import Certificate
from fsw.gains.table import GainTable
from fsw.interfaces import ActuatorCommand, SensorFrame, all_finite
from fsw.laws.base import GUARD_HELD, GUARD_TRUNCATED, ControlLaw, StepResult
from fsw.laws.factory import make_law
from fsw.laws.thetad import ThetaDSettings
from fsw.plant import FrameModel, Plant, compiled_prepare_of
from fsw.executive.rules import FRAME_INVALID, FRAME_STALE, FRAME_USABLE, frame_code, grid_position

EVENT_NONE = "none"
EVENT_INVALID_INPUT = "invalid_input"        # frame flagged invalid or state not finite
EVENT_NONFINITE_COMMAND = "nonfinite_command"  # the law returned NaN/inf
EVENT_OVERRUN_HOLD = "overrun_hold"          # the step slipped; the late command was discarded
EVENT_STALE_INPUT = "stale_input"            # the frame is not newer than the last one seen
#: the guard truncated the series at a (row, state) the convergence certificate certifies
EVENT_TRIP_IN_CERTIFIED = "guard_trip_in_certified_region"
#: the command exceeded the actuator's saturation and the flight software limited it
EVENT_COMMAND_LIMITED = "command_limited"
#: the frame events by :func:`fsw.executive.rules.frame_code`'s code
FRAME_EVENTS = tuple(event for _, event in sorted({
    FRAME_USABLE: EVENT_NONE, FRAME_INVALID: EVENT_INVALID_INPUT,
    FRAME_STALE: EVENT_STALE_INPUT}.items()))


class CycleRecord(NamedTuple):
    """What one flight cycle did (telemetry; a NamedTuple, cheap on the flight path).

    Attributes
    ----------
    cycle : int
        Cycle number (0-based).
    gain_cycle : int
        Gain-table row used.
    step : StepResult
        The law's output (command, per-term contributions, guard code).
    step_ns : int
        Measured control-step time, nanoseconds: from the cycle's start (the executive's tick
        start) to the command being ready; on the compiled tick, for a command issued as the
        law left it (finite, no command limit), once it is copied out of the law's output
        block (the step's shares and norms are copied after; a limited or held command is
        ready after the whole result is built and checked).
    event : str
        ``EVENT_*`` code of what the flight software did about bad input or output.
    """

    cycle: int
    gain_cycle: int
    step: StepResult
    step_ns: int
    event: str
    terms_planned: int = 0


class FlightSoftware:
    """One flight-software instance running one control law over one gain table."""

    def __init__(self, plant: Plant, table: GainTable, controller: str,
                 settings: ThetaDSettings, budget: CycleBudget | None = None,
                 law: ControlLaw | None = None, certificate: Certificate | None = None,
                 command_limit: np.ndarray | None = None, estimator: Estimator | None = None
                 ) -> None:
        if certificate is not None:
            certificate.check_against(tuple(plant.state_names), table.cycles, settings,
                                      table.content_hash)
        #: the convergence certificate a guard trip is checked against (None: no check)
        self.certificate = certificate
        #: per-control saturation of the issued command, control units (None: not limited here)
        self.command_limit = None if command_limit is None else np.asarray(command_limit, float)
        self.plant = plant
        self.table = table
        self.controller = controller
        self.law = law if law is not None else make_law(controller, plant, table, settings)
        # the grid, read once (the table's properties parse its metadata at every access)
        self._dt_ns, self._tf_ns, self._last_row = table.dt_ns, table.tf_ns, table.cycles - 1
        self.budget = budget
        self._exact_togo = getattr(settings, "time_to_go", "exact") == "exact"
        # a discrete table's feed-forward correction per interval (None: none to add)
        du_ff = table.arrays.get("du_ff") if table.form == "discrete" else None
        self._du_ff = du_ff if du_ff is not None and np.any(du_ff) else None
        # the plant's feed-forward and preparation of a frame, when it has them (the base
        # class's are none: not called)
        framed = isinstance(plant, FrameModel)
        self._feedforward = plant.feedforward if framed else None
        self._prepare = plant.prepare if framed else None
        # the executive's compiled tick (fsw/executive/compiled_tick.py) serves where the law steps compiled
        # and nothing of the plant's runs between frame and law, or its compiled twin does
        # (the law, the plant and the table are this flight software's for its life)
        law_reason = getattr(self.law, "compiled_tick_reason",
                             f"{type(self.law).__name__} has no compiled step")
        if law_reason is None and self._du_ff is not None:
            law_reason = "a discrete table's feed-forward correction is added in Python"
        plain = self._prepare is None and self._feedforward is None
        prepare = compiled_prepare_of(plant) if law_reason is None and not plain else None
        #: the plant's compiled prepare and feed-forward, for the compiled tick (None: none)
        self.native_prepare = None if prepare is None else prepare.check(plant)
        if law_reason is None and estimator is not None:
            law_reason = f"the {estimator.name} estimator runs before the law, in Python"
        if law_reason is None and not plain and self.native_prepare is None:
            law_reason = (f"{type(plant).__name__}'s prepare or feed-forward has no compiled "
                          f"twin")
        #: why the executive's compiled tick may not run this flight software's cycles (None:
        #: it may)
        self.compiled_tick_reason = law_reason
        #: whether the executive's compiled tick may run this flight software's cycles
        self.compiled_tick_ready = law_reason is None
        self._warm_up()
        self._cycle = 0
        self._last_u = np.zeros(plant.m)
        self._last_frame_ns: int | None = None
        self._last_guard = ""
        #: the compiled prepare's buffer last seen and the view of its model state (made once)
        self._prepared: tuple[np.ndarray | None, np.ndarray | None] = (None, None)
        #: the navigation filter the law flies on (None: the law flies on the frame)
        self.estimator = estimator
        #: every tick's estimate, in order (an estimator's run; empty without one)
        self.estimates: list[Estimate] = []
        self._used_last = False              # whether the last frame stepped to was used
        self._time_scheduled = plant.schedule[0] == "t"
        nav = getattr(estimator, "settings", None)
        #: the sensor's latency the estimator compensates (cycles), the period (s), and the
        #: commands issued since the oldest measurement still to come (docs/estimation.md)
        self._delay = int(getattr(nav, "delay_cycles", 0) or 0)
        self._period_s = float(getattr(nav, "period_s", 0.0) or 0.0)
        self._issued: deque = deque(maxlen=self._delay + 1)
        #: input-disturbance states the estimate carries after the plant's (0: none)
        self._disturbance = int(getattr(nav, "disturbance", 0) or 0)
        self._feedforward_d = bool(getattr(nav, "feedforward", False))
        #: the disturbance estimate the command cancels (None: none, or not fed forward)
        self._d_hat: np.ndarray | None = None
        read = getattr(nav, "measured", None)
        #: the frame's entries the flight software reads (None: every one): with a partial
        #: measurement the others are never read, so they need not be finite
        self._read = (None if read is None or framed or len(read) == plant.n
                      else np.asarray(read, dtype=np.intp))
        #: a frame model's feed-forward u_ff(t) at the last two frames the law ran on, as
        #: (t s, u_ff) (the estimator's model input is the command less u_ff over the interval)
        self._ff_seen: list[tuple[float, np.ndarray]] = []
        #: Fault injection point (CPU overload): busy time added inside the measured step, ns.
        #: Zero in flight; the engine sets it from the scenario's ``cpu_overload`` faults.
        self.injected_load_ns = 0

    def _warm_up(self) -> None:
        """Throw-away steps at boot, so that the first flight cycle pays no compilation or
        first-call cost: on row 0 and, where T0 is taken at the exact time-to-go, half a row
        past it (the carry of T0 from a row, compiled apart on some paths); the law is reset
        afterwards."""
        x = np.asarray(self.plant.defaults.get("x0", np.ones(self.plant.n)), dtype=float)
        x = x if x.shape == (self.plant.n,) else np.ones(self.plant.n)
        self.law.step(0, x)
        if self._exact_togo and 0 < self._dt_ns // 2 < self._tf_ns:
            self.law.step(0, x, s_ns=self._dt_ns // 2)
        self.law.reset()
        b = self.budget
        if (b is not None and b.overrun == "anytime" and self.law.n_terms > 1
                and b.base_ns == 0 and b.per_term_ns == 0):
            self._calibrate(x)                      # explicit estimates, when given, win

    def _calibrate(self, x: np.ndarray, repeats: int = 15) -> None:
        """Measure the step with T0 alone and with every term (medians of ``repeats``) to seed
        the anytime plan: base = T0-only time, per-term = the rest divided by the extra terms."""
        n = self.law.n_terms

        def median_ns(max_terms: int) -> int:
            samples = []
            for _ in range(repeats):
                t0 = time.perf_counter_ns()
                self.law.step(0, x, max_terms=max_terms)
                samples.append(time.perf_counter_ns() - t0)
            return int(np.median(samples))

        base = median_ns(1)
        full = median_ns(n)
        self.budget.base_ns = base
        self.budget.per_term_ns = max(1, (full - base) // (n - 1))
        self.law.reset()

    @classmethod
    def boot(cls, plant: Plant, table_path: str | os.PathLike[str], controller: str,
             settings: ThetaDSettings, expected_hash: str | None = None) -> "FlightSoftware":
        """Load the gain table from ``table_path`` (hash-checked) and build the flight software."""
        return cls(plant, gain_table.load(table_path, expected_hash), controller, settings)

    def gain_cycle(self, frame: SensorFrame) -> int:
        """Gain-table row for a frame: the row nearest the schedule value s (the frame's time, or
        its ``schedule`` value for plants scheduled on another variable), clamped to the grid.

        Nearest, not floor: between rows, floor uses a gain designed for more time-to-go than is
        left, a lag of up to one row; on the RLV (20-ft rows, 50 Hz loop) floor misses the
        touchdown requirement with the five-state model (γ = −1.40°) and nearest meets it
        (γ = −0.64°), and nearest is converged in the row size (docs/rlv.md). At grid points
        (time-scheduled plants) both are the same row."""
        return self.grid_of(frame)[0]

    def schedule_position_ns(self, frame: SensorFrame) -> int:
        """The frame's exact position on the gain grid, in the grid's integer units (ns of time,
        or 1e-9 of the schedule variable's unit: the RLV's downrange in nano-ft), in [0, tf]."""
        return self.grid_of(frame)[1]

    def grid_of(self, frame: SensorFrame) -> tuple[int, int]:
        """(:meth:`gain_cycle`, :meth:`schedule_position_ns`) of a frame, in one call (the
        flight path's): the rule :func:`fsw.executive.rules.grid_position`, which the compiled tick runs
        too."""
        schedule = frame.schedule
        if schedule is None:
            return grid_position(int(frame.t_ns), 0.0, False, self._dt_ns, self._last_row,
                                 self._tf_ns)
        return grid_position(0, float(schedule), True, self._dt_ns, self._last_row, self._tf_ns)

    def frame_event(self, frame: SensorFrame) -> str:
        """What the flight software makes of a frame before running the law: ``none`` (usable),
        ``invalid_input`` (flagged invalid, or a value or the schedule value not finite: no
        gain row can be trusted for it), ``stale_input`` (its time is not after the last
        usable frame's: a repeated or reordered frame). The rule: :func:`fsw.executive.rules.frame_code`, which
        the compiled tick runs too."""
        last, schedule = self._last_frame_ns, frame.schedule
        x = frame.x if self._read is None else frame.x[self._read]
        finite = all_finite(x) and (schedule is None or math.isfinite(schedule))
        return FRAME_EVENTS[frame_code(bool(frame.valid), finite, int(frame.t_ns),
                                       0 if last is None else last, last is not None)]

    def navigate(self, frame: SensorFrame, event: str, u_prev: np.ndarray) -> SensorFrame:
        """The frame the law flies on: ``frame`` with the estimator's estimate in place of its
        measured vector (docs/estimation.md); one estimate a tick, kept in :attr:`estimates`.
        The estimator predicts from the last frame's independent variable (the plant's: the
        time in s, or the schedule value) to this frame's with ``u_prev``, the command issued
        over the interval, and updates with the frame when it is usable (``event`` none); an
        unusable frame is predicted through. A frame whose independent variable is not finite,
        or before the last one's, or the same as a frame already used, moves nothing: the
        estimate stands. For a :class:`~fsw.plant.FrameModel` (J2) the estimator reads the
        frame's prepared flight-model state (the plant's context set from the frame on the way)
        and its model's input is the command less the plant's feed-forward (the feedback part
        the flight model's dynamics take)."""
        estimator = self.estimator
        delay = self._delay
        if delay:             # the commands since the measurement; the one applied before it
            self._issued.append(np.array(u_prev, dtype=float))
            u_prev = self._issued[0] if len(self._issued) > delay else np.zeros_like(u_prev)
        if self._time_scheduled:
            s = float(frame.t_ns) * 1e-9 - delay * self._period_s   # the measurement's time
        else:                                  # (a delayed frame's schedule value is its own)
            s = float("nan") if frame.schedule is None else float(frame.schedule)
        last = estimator.s
        usable = event == EVENT_NONE
        standing = (not math.isfinite(s) or (last is not None and s < last)
                    or (last is not None and s == last and (not usable or self._used_last))
                    or (delay and self._time_scheduled and s < 0.0))   # before the first one
        if standing:
            estimate = estimator.current()
        else:
            if self._ff_seen and last is not None:    # the model's input: the feedback part
                u_prev = u_prev - self._mean_feedforward(last, s)
            estimator.predict(s, u_prev)              # (a frame model's context still the last)
            y = None
            if usable:                                # a frame model's: its prepared state
                y = frame.x if self._prepare is None else self._prepare(frame)
            estimate = estimator.update(y)
            self._used_last = estimate.updated
        schedule = frame.schedule
        if delay and np.all(np.isfinite(estimate.x)):
            estimate, advance = self._carried_to_now(estimate)
            if not self._time_scheduled and schedule is not None:
                schedule = float(schedule) + advance   # the gains' row: now's, not the frame's
        self.estimates.append(estimate)
        x = estimate.x
        if self._disturbance:                         # [x̂; d̂]: the law flies on x̂
            n = x.shape[0] - self._disturbance
            x = x[:n]
            if self._feedforward_d:
                self._d_hat = estimate.x[n:]
        return SensorFrame(frame.t_ns, x, frame.valid, schedule)

    def _carried_to_now(self, estimate: Estimate) -> tuple[Estimate, float]:
        """A delayed frame's estimate carried over the ``delay`` intervals since its
        measurement (fewer in the first cycles: none before the run began) with the commands
        issued over them
        (:func:`fsw.estimation.latency.carried_forward`), and the independent variable's
        advance over them (a schedule plant's: at the estimate's rate)."""
        from fsw.estimation.latency import carried_forward

        st = self.estimator.settings
        steps = min(self._delay, len(self._issued) - 1)   # the intervals since (none before t0)
        commands = list(self._issued)[len(self._issued) - steps:] if steps else []
        model = getattr(self.estimator, "plant", self.plant)
        h = self._period_s
        if not self._time_scheduled:                  # the schedule's advance, at the estimate
            h = float(self.plant.schedule_rate(estimate.x[:self.plant.n])) * h
        x, P = carried_forward(model, estimate.x, estimate.P, st.W, commands, [h] * steps,
                               st.substeps)
        return Estimate(x, P, estimate.innovation, estimate.updated), h * steps

    def on_sensor(self, frame: SensorFrame, cycle_start_ns: int | None = None,
                  cycle: int | None = None,
                  feedback: np.ndarray | None = None,
                  event: str | None = None) -> tuple[ActuatorCommand, CycleRecord]:
        """Run one cycle on ``frame``; return the command and the cycle's record.

        ``cycle_start_ns`` is the ``perf_counter_ns`` reading at the start of the cycle (the
        executive passes its tick start); the step time is measured from it to the command being
        ready, so it includes everything the cycle did before the command. Default: now.
        ``cycle`` is the cycle number (default: one more than the previous call's). ``feedback``
        is what the gain multiplies (default: the measured state; a consensus error for a
        cooperative follower). ``event`` is :meth:`frame_event` of this frame when the caller
        has classified it already (the executive does, for its modes).
        """
        if cycle is not None:
            self._cycle = int(cycle)
        t_start = time.perf_counter_ns() if cycle_start_ns is None else cycle_start_ns
        x = frame.x
        planned = 0
        if event is None:
            event = self.frame_event(frame)
        if event != EVENT_NONE:
            k = self.grid_of(frame)[0]
            step = hold_step(self._last_u, self.law.n_terms)
        else:
            n_terms = self.law.n_terms
            planned = n_terms if self.budget is None else self.budget.plan_terms(n_terms)
            k, s_ns = self.grid_of(frame)
            if not self._exact_togo:
                s_ns = None                          # T0 at the row (time_to_go "row")
            if self._prepare is not None and self.estimator is None:
                x = self._prepare(frame)             # (with an estimator: navigate prepared it)
            step = self.law.step(k, x, planned, feedback, s_ns)
            u_ff = None if self._feedforward is None else self._feedforward()
            if self.estimator is not None and u_ff is not None:    # the reference's own
                self._ff_seen = (self._ff_seen + [(frame.t_ns * 1e-9, u_ff.copy())])[-2:]
            if self._du_ff is not None:              # a discrete table's sampled correction
                u_ff = self._du_ff[k] if u_ff is None else u_ff + self._du_ff[k]
            if self._d_hat is not None:              # the estimated input disturbance
                u_ff = -self._d_hat if u_ff is None else u_ff - self._d_hat
            if u_ff is not None:                     # u = Σ contributions + feed-forward
                step = _with_u(step, step.u + u_ff)
            finite = all_finite(step.u)
            # the frame is the last usable one once the law has run on it
            self._last_frame_ns = int(frame.t_ns)
            step, event = self._issuable(step, finite)
        return self._finish(frame, t_start, k, step, event, planned, x)

    def _mean_feedforward(self, t0: float, t1: float) -> np.ndarray:
        """u_ff(t) averaged over [t0, t1] (s): the last one seen moved to the interval's middle
        along the slope of the last two (a frame model's reference turns at the orbit's rate:
        over a 10-s cycle u_ff moves by ~1 % of itself, ~1 cm of position if held). The
        command is held over the interval; the tracking-error model takes u − u_ff(t)."""
        t_last, ff_last = self._ff_seen[-1]
        if len(self._ff_seen) < 2:
            return ff_last
        t_prev, ff_prev = self._ff_seen[0]
        if not t_last > t_prev:
            return ff_last
        middle = 0.5 * (t0 + t1)
        return ff_last + (ff_last - ff_prev) * ((middle - t_last) / (t_last - t_prev))

    def on_compiled_step(self, frame: SensorFrame, cycle_start_ns: int, cycle: int, k: int,
                         event: str, planned: int, used: int, guard_code: int,
                         finite: bool, prepared: np.ndarray | None = None
                         ) -> tuple[ActuatorCommand, CycleRecord]:
        """:meth:`on_sensor` after a compiled tick (:mod:`fsw.executive.compiled_tick`) has classified the
        frame (``event``), placed it on gain row ``k`` and, for a usable frame, run the law's
        compiled step (``used`` terms of ``planned``, guard ``guard_code``, the command
        ``finite`` or not; ``prepared``: what the plant's compiled prepare wrote, when it ran,
        which the plant adopts at once): the same checks, record and command from there."""
        self._cycle = cycle
        if event != EVENT_NONE:
            return self._finish(frame, cycle_start_ns, k, hold_step(self._last_u, self.law.n_terms),
                                event, 0, frame.x)
        x = frame.x
        if prepared is not None:
            # what the plant keeps of the frame, before the cycle's time is taken (as its
            # readable prepare's bookkeeping is), and the model state the law ran on (a view:
            # the buffer is written again only by the next tick, and _account reads it in this one)
            self.plant.adopt_prepared(prepared, frame.t_ns * 1e-9)
            if self._prepared[0] is not prepared:    # the tick's buffer is its own for its life
                self._prepared = (prepared, prepared[:self.plant.n])
            x = self._prepared[1]
        if not finite or self.command_limit is not None:    # the command is not issued as it is
            self._last_frame_ns = int(frame.t_ns)
            step, event = self._issuable(self.law.compiled_result(used, guard_code), finite)
            return self._finish(frame, cycle_start_ns, k, step, event, planned, x)
        # the command as the law left it: its copy is what is issued, so the step's time is
        # taken there; the frame's bookkeeping and the step's shares and norms (telemetry of
        # the step) come after
        u = self.law.compiled_command()
        step_ns = self._step_time(cycle_start_ns)
        self._last_frame_ns = int(frame.t_ns)
        return self._account(frame, step_ns, k, self.law.compiled_result(used, guard_code, u),
                             event, planned, x)

    def _issuable(self, step: StepResult, finite: bool) -> tuple[StepResult, str]:
        """The law's step as it may be issued, and the event: a non-finite command holds the
        last one; a command beyond the actuator's saturation is limited here."""
        if not finite:
            return hold_step(self._last_u, self.law.n_terms), EVENT_NONFINITE_COMMAND
        if self.command_limit is not None:
            limited = np.clip(step.u, -self.command_limit, self.command_limit)
            if not np.array_equal(limited, step.u):
                return _with_u(step, limited), EVENT_COMMAND_LIMITED
        return step, EVENT_NONE

    def _finish(self, frame: SensorFrame, t_start: int, k: int, step: StepResult, event: str,
                planned: int, x: np.ndarray) -> tuple[ActuatorCommand, CycleRecord]:
        """The cycle from the command being ready: its time taken, then :meth:`_account`."""
        return self._account(frame, self._step_time(t_start), k, step, event, planned, x)

    def _step_time(self, t_start: int) -> int:
        """The step's time, ns, from ``t_start`` (``perf_counter_ns``) to now, the command
        ready (an injected load spun first: it stands for more work in the step)."""
        if self.injected_load_ns:
            _busy_wait(self.injected_load_ns)
        return time.perf_counter_ns() - t_start

    def _account(self, frame: SensorFrame, step_ns: int, k: int, step: StepResult, event: str,
                 planned: int, x: np.ndarray) -> tuple[ActuatorCommand, CycleRecord]:
        """The cycle after its time (``step_ns``) is taken: the certificate's look at a guard
        trip, the budget's account, the record and the command."""
        # a guard trip (a truncation, or the cycle a hold latches) at a certified state:
        # telemetry about the step, looked up after its time is taken
        if self.certificate is not None and event == EVENT_NONE:
            tripped = step.guard == GUARD_TRUNCATED or (step.guard == GUARD_HELD
                                                        and self._last_guard != GUARD_HELD)
            if tripped and self.certificate.certifies(k, x):
                event = EVENT_TRIP_IN_CERTIFIED
        self._last_guard = step.guard
        n_terms = self.law.n_terms
        if self.budget is not None and self.budget.record(self._cycle, step_ns, planned or n_terms,
                                                          n_terms):
            step = hold_step(self._last_u, n_terms)
            event = EVENT_OVERRUN_HOLD
        record = CycleRecord(self._cycle, k, step, step_ns, event, planned)
        self._last_u = step.u
        command = ActuatorCommand(frame.t_ns, step.u, self._cycle)
        self._cycle += 1
        return command, record


def _with_u(step: StepResult, u: np.ndarray) -> StepResult:
    """``step`` with the command ``u`` (NamedTuple._replace, without its generic machinery:
    a field added to StepResult must be passed on here)."""
    return StepResult(u, step.contributions, step.terms_used, step.term_norms, step.guard)


def _busy_wait(ns: int) -> None:
    """Spin for ``ns`` nanoseconds (a CPU overload, not a sleep that would yield the core)."""
    end = time.perf_counter_ns() + ns
    while time.perf_counter_ns() < end:
        pass


def hold_step(u: np.ndarray, n_terms: int) -> StepResult:
    """A step result that holds the command ``u`` without running the law (zero terms used)."""
    contributions = np.zeros((n_terms, u.shape[0]))
    return StepResult(u.copy(), contributions, 0, np.zeros(n_terms), "held_last_command")

"""The cycle engine: the one loop every run mode goes through.

Per cycle k (t_k = k·period, integer ns), for every vehicle in order:

1. the pacer waits for cycle k's wall instant (``realtime``; nothing in ``fast``/``lockstep``);
2. fault windows that open or close are announced to the observers;
3. each vehicle's truth is measured and its sensor makes the frame (sensor faults applied to
   controlled vehicles);
4. the **link** hands the frames to the flight segment and returns its commands (a direct call,
   a worker thread in lockstep, or MAVLink datagrams to another process);
5. each controlled vehicle's actuator turns its command into the input the truth integrates
   (actuator faults applied); an uncontrolled vehicle integrates zero input; every truth
   advances one period;
6. the **observers** (MCAP log, Rerun file or live stream, MAVLink framing …) are handed the
   cycle, after the flight step: nothing they do is inside the measured control step. After
   the last cycle each observer settles (finishes what it was handed) inside the loop's wall
   time.

The run ends after ``max_cycles`` or when any truth is done (touchdown, envelope exit). The loop
keeps, per vehicle, what the run summary needs (:class:`Track`); what the flight software did is
in its executives' records. For the loop's duration the objects made before it are frozen out
of Python's garbage collector (:func:`fsw.heap.frozen_heap`), so a full collection does not
pause a control step for tens of milliseconds; no thread of the run's own runs beside the loop
(the log writer is a process, the progress bar is drawn from the loop).
"""

from __future__ import annotations

import time
from array import array
from dataclasses import dataclass
from typing import Any, Callable, Mapping, NamedTuple, Protocol, Sequence

import numpy as np

from fsw.flight_software import CycleRecord
from fsw.heap import frozen_heap
from fsw.interfaces import ActuatorCommand, SensorFrame
from sim.engine.pacing import Pacer
from sim.environment.actuators import ActuatorModel
from sim.environment.faults import FaultPlan
from sim.environment.sensors import SensorModel
from sim.truth import TruthModel

Vehicle = str | None

#: a kept frame's kind (:meth:`Track.frame`): its bits
FRAME_VALID, FRAME_SCHEDULED = 1, 2


@dataclass
class VehicleModels:
    """One vehicle's truth-side models. ``actuator`` None: the vehicle is not controlled (it
    integrates a zero input of ``m`` entries)."""

    name: Vehicle
    truth: TruthModel
    sensor: SensorModel
    actuator: ActuatorModel | None
    m: int


class VehicleCycle(NamedTuple):
    """What one vehicle did in one cycle, as observers see it (a NamedTuple: one per vehicle
    and cycle).

    ``truth_state`` and ``x_measured`` are taken at the cycle's start (before propagation);
    ``command``/``u_applied``/``record`` are None for an uncontrolled vehicle, and ``record`` is
    None when the flight software runs behind a link that does not return it (another process).
    """

    name: Vehicle
    truth: TruthModel
    truth_state: np.ndarray
    x_measured: np.ndarray
    frame: SensorFrame
    command: ActuatorCommand | None
    u_applied: np.ndarray | None
    record: CycleRecord | None


class Link(Protocol):
    """How the engine reaches the flight segment."""

    def exchange(self, frames: Mapping[Vehicle, SensorFrame], k: int
                 ) -> dict[Vehicle, ActuatorCommand]:
        """The frames of cycle ``k`` in, the commands of the controlled vehicles out."""
        ...

    def record(self, vehicle: Vehicle) -> CycleRecord | None:
        """The vehicle's latest cycle record, when the flight side is in this process."""
        ...

    def inject_load(self, vehicle: Vehicle, ns: int) -> None:
        """Fault injection: busy time added inside the vehicle's measured step."""
        ...

    def stats(self) -> dict[str, Any]:
        ...

    def close(self) -> None:
        ...


class Observer(Protocol):
    """A sink of the run's cycles (see sim/engine/observers): built as ``cls(cfg, ctx)`` after
    ``cls.check(cfg, ctx)`` has accepted its settings (before anything opens)."""

    @staticmethod
    def check(cfg: Mapping[str, Any], ctx: Any) -> None:
        """Refuse bad settings (ConfigError) without opening anything."""
        ...

    def on_cycle(self, k: int, t_ns: int, cycle: Sequence[VehicleCycle]) -> None:
        ...

    def on_event(self, k: int, t_ns: int, kind: str, detail: str,
                 vehicle: Vehicle = None) -> None:
        ...

    # optional: ``start(self, tracks) -> None``, called before the first cycle with the loop's
    # tracks (by vehicle), which it may read, never write, up to the cycle it is handed

    # optional: ``settle(self) -> None``, called after the last cycle inside the loop's wall
    # time, waits until everything handed over is written (a writer on another core that fell
    # behind is the loop's cost too)

    def finish(self, run: "LoopRun", outcomes: Mapping[Vehicle, dict]) -> dict[str, Any]:
        """After the last cycle: publish the outcomes; returns what the summary's ``log`` gets."""
        ...

    def close(self) -> None:
        """Release files, sockets and threads (always called, also after a failure)."""
        ...


class Track:
    """One vehicle over the run, in arrays preallocated for ``capacity`` cycles (no per-cycle
    objects kept): cycle-start values and the end as the last row (``t_ns``, ``x``,
    ``truth_state`` and the running costs so far, ``schedule``: K + 1 rows), its commands and
    the inputs its truth integrated (``u``, ``u_applied``: K rows for a controlled vehicle,
    else 0).

    For an observer that reads the cycles' frames and costs from here (:meth:`keep_frames`:
    the MCAP log's windows) the track keeps those too: each cycle's running costs after it are
    the next row's (the last one's the truth's now: :meth:`costs_after`), and the frames are
    remade from the measurements where they are a function of them alone, else kept a cycle
    (:meth:`frame`)."""

    def __init__(self, capacity: int) -> None:
        self._cap = capacity + 1
        self._k = 0                       # rows of cycle-start values written
        self._ku = 0                      # rows of commands written
        self._t = np.zeros(self._cap, dtype=np.int64)
        self._sched = np.zeros(self._cap)
        self._x: np.ndarray | None = None
        self._state: np.ndarray | None = None      # the truth's state, then its two costs
        self._u: np.ndarray | None = None
        self._ua: np.ndarray | None = None
        #: The input the truth integrated last cycle (actuator faults hold it).
        self.last_applied: np.ndarray | None = None
        #: Whether an observer reads the frames from the track (:meth:`keep_frames`), and
        #: whether the loop hands it each cycle's frame (:meth:`frame`; else they are remade).
        self.frames_wanted = self.keeps_frames = False
        self._remake: Callable[[np.ndarray], np.ndarray] | None = None
        self._costs_now: Callable[[], tuple[float, float]] | None = None
        self._scheduled = False          # whether the measurements carry a schedule value
        self._fx: np.ndarray | None = None
        self._fkind = bytearray()
        self._fsched = array("d")

    def keep_frames(self) -> None:
        """Keep each cycle's sensor frame (what the flight software was handed), for an
        observer that reads the frames from here rather than keeping its own copy a cycle
        (the MCAP log's windows): called before the first cycle. A run without such an
        observer keeps none of it."""
        self.frames_wanted = True

    def keep_from(self, remake: Callable[[np.ndarray], np.ndarray] | None,
                  costs_now: Callable[[], tuple[float, float]]) -> None:
        """The loop's answer to :meth:`keep_frames`, before the first cycle: the frames'
        values are ``remake(measurements)`` (a sensor whose frame is a function of its
        measurement alone, no fault changing it: valid, with the measured schedule value),
        else (None) the loop hands each frame over (:meth:`frame`); ``costs_now()``: the
        truth's running costs now (:meth:`costs_after`)."""
        self._remake, self._costs_now = remake, costs_now
        self.keeps_frames = remake is None
        if self.keeps_frames:
            self._fkind = bytearray(self._cap)
            self._fsched = array("d", bytes(8 * self._cap))

    def frame(self, frame: SensorFrame) -> None:
        """Keep the cycle's frame (after :meth:`start`): its values, validity and schedule
        value (float64, as a frame holds them)."""
        k = self._k - 1
        fx = self._fx
        if fx is None:
            fx = self._fx = np.zeros((self._cap, frame.x.shape[0]))
        fx[k] = frame.x
        schedule = frame.schedule
        if schedule is None:
            self._fkind[k] = FRAME_VALID if frame.valid else 0
        else:
            self._fkind[k] = (FRAME_VALID | FRAME_SCHEDULED) if frame.valid else FRAME_SCHEDULED
            self._fsched[k] = schedule

    def start(self, t_ns: int, x: np.ndarray, state_and_costs: np.ndarray,
              schedule: float | None) -> None:
        """Record a cycle's start (or the run's end): the time, the measurement, the truth's
        state followed by its two running costs so far (``TruthModel.state_and_costs``) and
        the schedule value."""
        if self._x is None:
            self._x = np.zeros((self._cap, x.shape[0]))
            self._state = np.zeros((self._cap, state_and_costs.shape[0]))
            self._scheduled = schedule is not None
        k = self._k
        self._t[k] = t_ns
        self._x[k] = x
        self._state[k] = state_and_costs
        self._sched[k] = np.nan if schedule is None else schedule
        self._k = k + 1

    def command(self, u: np.ndarray, u_applied: np.ndarray) -> None:
        """Record a cycle's command and the input the truth integrated."""
        if self._u is None:
            self._u = np.zeros((self._cap - 1, u.shape[0]))
            self._ua = np.zeros((self._cap - 1, u_applied.shape[0]))
        self._u[self._ku] = u
        self._ua[self._ku] = u_applied
        self._ku += 1
        self.last_applied = u_applied

    t_ns = property(lambda self: self._t[:self._k])
    x = property(lambda self: self._x[:self._k])
    truth_state = property(lambda self: self._state[:self._k, :-2])
    schedule = property(lambda self: self._sched[:self._k])
    u = property(lambda self: self._u[:self._ku] if self._u is not None else np.zeros((0, 0)))
    u_applied = property(lambda self: self._ua[:self._ku] if self._ua is not None
                         else np.zeros((0, 0)))

    def frames(self, k0: int, k1: int) -> tuple[np.ndarray, bytes, bytes]:
        """Cycles ``k0`` … ``k1 − 1``'s frames (:meth:`keep_frames`): their values (rows),
        kinds (a byte a cycle: :data:`FRAME_VALID`, :data:`FRAME_SCHEDULED`) and schedule
        values (float64 bytes, 0 where a frame has none). A remade frame's schedule value is
        its measurement's (a truth gives one every cycle or never)."""
        if self._remake is None:
            return (self._fx[k0:k1], bytes(self._fkind[k0:k1]),
                    self._fsched[k0:k1].tobytes())
        values = self._remake(self._x[k0:k1])
        if not self._scheduled:
            return values, bytes((FRAME_VALID,)) * (k1 - k0), bytes(8 * (k1 - k0))
        return (values, bytes((FRAME_VALID | FRAME_SCHEDULED,)) * (k1 - k0),
                self._sched[k0:k1].tobytes())

    def costs_after(self, k0: int, k1: int) -> bytes:
        """The truth's running costs after each of cycles ``k0`` … ``k1 − 1`` (state, then
        control cost, float64 bytes): the next cycle's start row's, and for a cycle whose next
        has not started (the last one handed to the observers) the truth's now (nothing
        propagates the truth between a cycle's end and the next one's start)."""
        have = min(k1, self._k - 1)             # cycles before ``have`` have their next row
        if have < k1 - 1:
            raise ValueError(f"cycles {k0}..{k1 - 1}: cycle {have} has not ended")
        kept = self._state[k0 + 1:have + 1, -2:].tobytes()
        if have == k1:
            return kept
        return kept + array("d", self._costs_now()).tobytes()


@dataclass
class LoopRun:
    """What the loop measured."""

    cycles: int
    period_ns: int
    tracks: dict[Vehicle, Track]
    wall_s: float
    pacing_stats: dict[str, Any]
    link_stats: dict[str, Any]


def run_loop(vehicles: Sequence[VehicleModels], link: Link, period_ns: int, max_cycles: int,
             faults: FaultPlan, pacer: Pacer | None = None,
             observers: Sequence[Observer] = (),
             progress: Callable[[int, int], None] | None = None) -> LoopRun:
    """Run the cycles (module docstring). Observers are not closed here (the caller owns them)."""
    with frozen_heap():              # no full collection walks the boot's heap mid-step
        return _cycles(vehicles, link, period_ns, max_cycles, faults, pacer, observers, progress)


def _costs_of(truth: TruthModel) -> Callable[[], tuple[float, float]]:
    """The function that gives ``truth``'s running costs now (state, control)."""
    return lambda: (truth.state_cost, truth.control_cost)


def _any_done(vehicles: Sequence[VehicleModels]) -> bool:
    """Whether any vehicle's truth is done (a loop: a generator costs a cycle more)."""
    for v in vehicles:
        if v.truth.done:
            return True
    return False


def _cycles(vehicles: Sequence[VehicleModels], link: Link, period_ns: int, max_cycles: int,
            faults: FaultPlan, pacer: Pacer | None, observers: Sequence[Observer],
            progress: Callable[[int, int], None] | None) -> LoopRun:
    tracks = {v.name: Track(max_cycles) for v in vehicles}
    for obs in observers:            # optional: an observer that reads the tracks as they fill
        start = getattr(obs, "start", None)
        if start is not None:
            start(tracks)
    for v in vehicles:               # frames an observer reads from the tracks: remade from
        tr = tracks[v.name]          # the measurements where they are a function of them alone
        if tr.frames_wanted:
            controlled = v.actuator is not None
            pure = v.sensor.pure and not (controlled and faults.changes_frames(v.name))
            tr.keep_from(v.sensor.values_of if pure else None, _costs_of(v.truth))
    zeros = {v.name: np.zeros(v.m) for v in vehicles}
    every = max(1, max_cycles // 200)
    if pacer is not None:
        pacer.start()
    windowed = bool(faults.faults)           # no fault windows: nothing to apply per cycle
    t_start = time.perf_counter()
    k = 0
    done = _any_done(vehicles)
    while k < max_cycles and not done:
        if pacer is not None:
            pacer.wait(k)
        t_k = k * period_ns
        for detail in (faults.transitions(k, t_k) if windowed else ()):
            for obs in observers:
                obs.on_event(k, t_k, "fault", detail)
        frames: dict[Vehicle, SensorFrame] = {}
        starts = []
        for v in vehicles:
            x_meas, schedule = v.truth.measurement()
            values = v.truth.state_and_costs
            tr = tracks[v.name]
            tr.start(t_k, x_meas, values, schedule)
            frame = v.sensor.measure(t_k, x_meas, schedule)
            if v.actuator is not None and windowed:
                frame = faults.sensor(frame, v.name)
                link.inject_load(v.name, faults.load_ns(t_k, v.name))
            if tr.keeps_frames:
                tr.frame(frame)
            frames[v.name] = frame
            starts.append((values[:-2], x_meas))
        commands = link.exchange(frames, k)
        cycle = []
        for v, (state, x_meas) in zip(vehicles, starts):
            tr = tracks[v.name]
            if v.actuator is None:
                command = u_k = None
                v.truth.propagate(zeros[v.name], period_ns)
            else:
                command = commands[v.name]
                u_k = v.actuator.apply(command.u, period_ns)
                if windowed:
                    before = tr.last_applied if tr.last_applied is not None else zeros[v.name]
                    u_k = faults.actuator(t_k, u_k, before, v.name)
                tr.command(command.u, u_k)
                v.truth.propagate(u_k, period_ns)
            cycle.append(VehicleCycle(v.name, v.truth, state, x_meas, frames[v.name], command, u_k,
                                      link.record(v.name) if command is not None else None))
        for obs in observers:
            obs.on_cycle(k, t_k, cycle)
        faults.after_cycle(k)
        k += 1
        done = _any_done(vehicles)
        if progress is not None and (k % every == 0 or k == max_cycles or done):
            progress(k, max_cycles)
    for obs in observers:
        settle = getattr(obs, "settle", None)      # optional: observers that write behind
        if settle is not None:
            settle()
    wall_s = time.perf_counter() - t_start
    for v in vehicles:                       # the end state closes every track
        tracks[v.name].start(k * period_ns, v.truth.measurement()[0], v.truth.state_and_costs,
                             None)
    return LoopRun(cycles=k, period_ns=period_ns, tracks=tracks, wall_s=wall_s,
                   pacing_stats=pacer.stats(k) if pacer is not None else {},
                   link_stats=link.stats())


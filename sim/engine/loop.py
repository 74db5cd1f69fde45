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
   advances one period, then takes its process-noise kick if the scenario has process noise
   (:mod:`sim.environment.process_noise`);
6. the **observers** (MCAP log, Rerun file or live stream, MAVLink framing …) are handed the
   cycle, after the flight step: nothing they do is inside the measured control step. After
   the last cycle each observer settles (finishes what it was handed) inside the loop's wall
   time.

The run ends after ``max_cycles`` or when any truth is done (touchdown, envelope exit). The loop
keeps, per vehicle, what the run summary needs (:class:`Track`); what the flight software did is
in its executives' records. For the loop's duration the objects made before it are frozen out
of Python's garbage collector (:func:`fsw.runtime.heap.frozen_heap`), so a full collection does not
pause a control step for tens of milliseconds; no thread of the run's own runs beside the loop
(the log writer is a process, the progress bar is drawn from the loop).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable, Mapping, NamedTuple, Protocol, Sequence

import numpy as np

from fsw.executive.flight_software import CycleRecord
from fsw.runtime.heap import frozen_heap
from fsw.interfaces import ActuatorCommand, SensorFrame
from sim.engine.pacing import Pacer
from sim.engine.track import Track
from sim.environment.actuators import ActuatorModel
from sim.environment.faults import FaultPlan
from sim.environment.process_noise import ProcessNoise
from sim.environment.sensors import SensorModel
from sim.truth import TruthModel

Vehicle = str | None


@dataclass
class VehicleModels:
    """One vehicle's truth-side models. ``actuator`` None: the vehicle is not controlled (it
    integrates a zero input of ``m`` entries)."""

    name: Vehicle
    truth: TruthModel
    sensor: SensorModel
    actuator: ActuatorModel | None
    m: int
    #: the truth's process noise (None: a deterministic truth), kicked after each cycle
    process_noise: ProcessNoise | None = None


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

    # optional: ``on_stop(self, ending: dict) -> None``, called when the run stops early (an
    # exception, an interrupt) before ``close``, with how it ended
    # (:func:`telemetry.run_end.ending_of`)

    def finish(self, run: "LoopRun", outcomes: Mapping[Vehicle, dict]) -> dict[str, Any]:
        """After the last cycle: publish the outcomes; returns what the summary's ``log`` gets."""
        ...

    def close(self) -> None:
        """Release files, sockets and threads (always called, also after a failure)."""
        ...


class TruthDiverged(RuntimeError):
    """The truth's state became non-finite (the law or the plant drove it to overflow): the
    run's numbers mean nothing past that cycle, so the run is aborted, naming it."""


def first_divergence(run: "LoopRun") -> tuple[Any, int, int] | None:
    """(vehicle, cycle, t_ns) of the first cycle whose truth state is not finite, or None."""
    for vehicle, track in run.tracks.items():
        state = track.truth_state
        if state.size and not np.isfinite(state).all():
            bad = int(np.argmin(np.isfinite(state).all(axis=1)))
            return vehicle, bad, int(track.t_ns[bad])
    return None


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


def _kick(v: VehicleModels, schedule_before: float | None, period_ns: int) -> None:
    """The truth's process-noise kick for the cycle just flown: over the cycle period (s), or
    over the schedule variable's advance for a plant scheduled on one (the RLV: ft flown)."""
    ds = (period_ns * 1e-9 if schedule_before is None
          else v.truth.measurement()[1] - schedule_before)
    v.truth.perturb(v.process_noise.kick(ds))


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
    if progress is not None:
        progress(0, max_cycles)
    try:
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
                starts.append((values[:-2], x_meas, schedule))
            commands = link.exchange(frames, k)
            cycle = []
            for v, (state, x_meas, schedule) in zip(vehicles, starts):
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
                if v.process_noise is not None and not v.truth.done:
                    _kick(v, schedule, period_ns)
                cycle.append(VehicleCycle(v.name, v.truth, state, x_meas, frames[v.name], command, u_k,
                                          link.record(v.name) if command is not None else None))
            for obs in observers:
                obs.on_cycle(k, t_k, cycle)
            faults.after_cycle(k)
            k += 1
            done = _any_done(vehicles)
            if progress is not None and (k % every == 0 or k == max_cycles or done):
                progress(k, max_cycles)
    except BaseException as exc:    # where the run stopped, for the interrupt's one line
        exc.stopped_at_cycle = k
        raise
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


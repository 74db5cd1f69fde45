"""One vehicle's run as the engine keeps it (:class:`Track`): arrays preallocated for the run's
cycles, written by the loop (sim/engine/loop.py) and read by the run summary and the observers
(the MCAP log's windows, sim/engine/log_rows.py)."""

from __future__ import annotations

from array import array
from typing import Callable

import numpy as np

from fsw.interfaces import SensorFrame
from telemetry.cycle_rows import FRAME_SCHEDULED, FRAME_VALID   # the windows' frame kinds


class Track:
    """One vehicle over the run, in arrays preallocated for ``capacity`` cycles (no per-cycle
    objects kept): cycle-start values and the end as the last row (``t_ns``, ``x``,
    ``truth_state`` and the running costs so far, ``schedule``: K + 1 rows), its commands and
    the inputs its truth integrated (``u``, ``u_applied``: K rows for a controlled vehicle,
    else 0).

    The running costs after each cycle are the next row's (the last cycle's the truth's now:
    :meth:`costs_after`). For an observer that reads the frames from here (:meth:`keep_frames`:
    the MCAP log's windows) the track has them too: remade from the measurements where they are
    a function of them alone, else kept a cycle (:meth:`frame`)."""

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

"""Links between the engine and the flight segment (:class:`sim.engine.loop.Link`).

* :class:`DirectLink`: a function call on the engine's thread (``fast`` and ``realtime`` pacing).
* :class:`ThreadLockstep`: the flight segment in its own thread behind two queues, the way the
  two-process HIL mode runs it behind a MAVLink socket (:class:`sim.engine.hil.MavlinkLink`):
  the truth side blocks on each command with a timeout, and a flight side that does not answer
  in time aborts the run cleanly with :class:`LockstepTimeout`. The exchanged data are the same
  as in ``fast`` mode, so the results are the same bits.
"""

from __future__ import annotations

import queue
import threading
import time
from typing import Mapping

import numpy as np

from fsw.executive.flight_software import CycleRecord
from fsw.interfaces import ActuatorCommand, SensorFrame
from fsw.executive.segment import FlightSegment, Vehicle


class LockstepTimeout(RuntimeError):
    """The flight side sent no command for a frame within the timeout."""


class DirectLink:
    """The flight segment called in the engine's thread."""

    def __init__(self, segment: FlightSegment) -> None:
        self.segment = segment

    def exchange(self, frames: Mapping[Vehicle, SensorFrame], k: int
                 ) -> dict[Vehicle, ActuatorCommand]:
        return self.segment.step(frames)

    def record(self, vehicle: Vehicle) -> CycleRecord | None:
        return self.segment.executives[vehicle].last_record

    def inject_load(self, vehicle: Vehicle, ns: int) -> None:
        self.segment.executives[vehicle].fsw.injected_load_ns = ns

    def stats(self) -> dict:
        return {}

    def close(self) -> None:
        pass


class ThreadLockstep(DirectLink):
    """Frames → commands exchange with the flight segment running in a worker thread.

    Parameters
    ----------
    segment : FlightSegment
    timeout_s : float
        How long the truth waits for each cycle's commands.
    """

    def __init__(self, segment: FlightSegment, timeout_s: float = 1.0) -> None:
        super().__init__(segment)
        self.timeout_s = float(timeout_s)
        self._to_fsw: queue.Queue[Mapping | None] = queue.Queue(maxsize=1)
        self._to_sim: queue.Queue[dict | BaseException] = queue.Queue(maxsize=1)
        self.round_trip_ns: list[int] = []
        self._thread = threading.Thread(target=self._serve, name="fsw-lockstep", daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while True:
            frames = self._to_fsw.get()
            if frames is None:
                return
            try:
                self._to_sim.put(self.segment.step(frames))
            except BaseException as exc:          # hand the failure to the truth side
                self._to_sim.put(exc)
                return

    def exchange(self, frames: Mapping[Vehicle, SensorFrame], k: int
                 ) -> dict[Vehicle, ActuatorCommand]:
        """Send the frames, wait for the commands (raises :class:`LockstepTimeout`)."""
        t0 = time.perf_counter_ns()
        self._to_fsw.put(frames, timeout=self.timeout_s)
        try:
            reply = self._to_sim.get(timeout=self.timeout_s)
        except queue.Empty:
            t_ns = next(iter(frames.values())).t_ns
            raise LockstepTimeout(f"lockstep: no command for cycle {k} (t = {t_ns} ns) "
                                  f"within {self.timeout_s:g} s") from None
        if isinstance(reply, BaseException):
            raise reply
        self.round_trip_ns.append(time.perf_counter_ns() - t0)
        return reply

    def close(self) -> None:
        """Stop the flight thread."""
        try:
            self._to_fsw.put(None, timeout=self.timeout_s)
        except queue.Full:
            pass
        self._thread.join(timeout=self.timeout_s)

    def stats(self) -> dict[str, float]:
        """``lockstep_rtt_median_us`` and ``lockstep_rtt_p99_us`` of the frame → command exchange."""
        if not self.round_trip_ns:
            return {}
        rtt = np.asarray(self.round_trip_ns, dtype=float) / 1e3
        return {"lockstep_rtt_median_us": float(np.median(rtt)),
                "lockstep_rtt_p99_us": float(np.percentile(rtt, 99))}

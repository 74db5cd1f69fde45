"""Lockstep: the truth hands each frame to the flight software and waits for its command.

:class:`ThreadLockstep` runs the flight executive in its own thread behind two queues, the way
the two-process HIL mode runs it behind a MAVLink socket: the truth side blocks on each command
with a timeout, and a flight side that does not answer in time aborts the run cleanly with
:class:`LockstepTimeout`. The exchanged data are the same as in ``fast`` mode, so the results are
the same bits.
"""

from __future__ import annotations

import queue
import threading
import time

import numpy as np

from fsw.executive import FlightExecutive
from fsw.interfaces import ActuatorCommand, SensorFrame


class LockstepTimeout(RuntimeError):
    """The flight side sent no command for a frame within the timeout."""


class ThreadLockstep:
    """Frame → command exchange with a flight executive running in a worker thread.

    Parameters
    ----------
    executive : FlightExecutive
    timeout_s : float
        How long the truth waits for each command.
    """

    def __init__(self, executive: FlightExecutive, timeout_s: float = 1.0) -> None:
        self.executive = executive
        self.timeout_s = float(timeout_s)
        self._to_fsw: queue.Queue[SensorFrame | None] = queue.Queue(maxsize=1)
        self._to_sim: queue.Queue[ActuatorCommand | BaseException] = queue.Queue(maxsize=1)
        self.round_trip_ns: list[int] = []
        self._thread = threading.Thread(target=self._serve, name="fsw-lockstep", daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while True:
            frame = self._to_fsw.get()
            if frame is None:
                return
            try:
                self._to_sim.put(self.executive.tick(frame))
            except BaseException as exc:          # hand the failure to the truth side
                self._to_sim.put(exc)
                return

    def exchange(self, frame: SensorFrame, cycle: int) -> ActuatorCommand:
        """Send ``frame``, wait for its command (raises :class:`LockstepTimeout`)."""
        t0 = time.perf_counter_ns()
        self._to_fsw.put(frame, timeout=self.timeout_s)
        try:
            reply = self._to_sim.get(timeout=self.timeout_s)
        except queue.Empty:
            raise LockstepTimeout(f"lockstep: no command for cycle {cycle} (t = {frame.t_ns} ns) "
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

"""MAVLink 2 messages of the two-process HIL mode: state from the truth, commands from the flight.

Truth → flight, one UDP datagram per cycle:
  - NAMED_VALUE_FLOAT (251) ``name = "schedule"``, ``value`` = the gain-schedule value (RLV:
    downrange, ft), only for plants scheduled on a state variable;
  - ODOMETRY (331): ``time_usec`` = cycle time (µs), the measured vector in the fields
    ``x, y, z, vx, vy, vz, rollspeed, pitchspeed, yawspeed`` in that order (at most
    :data:`MAX_STATE` values, unused fields 0), ``q`` = identity, both covariances unknown
    (first element NaN, as the message definition asks), ``frame_id`` = MAV_FRAME_LOCAL_NED,
    ``quality`` = 100 for a valid frame and 0 for an invalid one, ``reset_counter`` = the cycle
    number mod 256.
Flight → truth: HIL_ACTUATOR_CONTROLS (93) with ``time_usec`` of the state it answers, the
command in ``controls[0:m]`` (physical units), the LOCKSTEP flag set.
Both sides: HEARTBEAT (system status ACTIVE while running; POWEROFF from the truth ends the run).

All payload floats are float32: the flight software computes on the float32-rounded state and the
truth integrates the float32-rounded command (docs/telemetry.md gives the measured effect); a
value beyond the float32 range is sent as ±inf (the flight side then holds: invalid input).
System ids: truth 1, flight 2 (component 1 on both).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from telemetry.mavlink_commands import LOCKSTEP_FLAG, float32_list

#: ODOMETRY fields that carry the measured vector, in order.
STATE_FIELDS = ("x", "y", "z", "vx", "vy", "vz", "rollspeed", "pitchspeed", "yawspeed")
MAX_STATE = len(STATE_FIELDS)
SIM_SYSTEM_ID = 1
FSW_SYSTEM_ID = 2
SCHEDULE_NAME = b"schedule"
_UNKNOWN_COVARIANCE = [math.nan] + [0.0] * 20


class _Buffer:
    """pymavlink's output file: collects the frames of one datagram."""

    def __init__(self) -> None:
        self.data = bytearray()

    def write(self, frame: bytes) -> None:
        self.data += frame


@dataclass(frozen=True)
class StateMessage:
    """What the flight side decodes from one truth datagram (float32 values as float64)."""

    t_usec: int
    cycle_mod_256: int
    x: np.ndarray
    valid: bool
    schedule: float | None


class HilCodec:
    """Encode and parse the HIL messages of one side of the link.

    Parameters
    ----------
    system_id : int
        This side's MAVLink system id (:data:`SIM_SYSTEM_ID` or :data:`FSW_SYSTEM_ID`).

    Parsing is robust: a corrupted frame is dropped and counted in :attr:`bad_frames`, never
    raised; messages of other types are counted in :attr:`unexpected`.
    """

    def __init__(self, system_id: int) -> None:
        self._out = _Buffer()
        self._mav = mavlink2.MAVLink(self._out, srcSystem=system_id, srcComponent=1)
        self._rx = mavlink2.MAVLink(None)
        self._rx.robust_parsing = True
        self.bad_frames = 0
        self.unexpected = 0

    def _take(self) -> bytes:
        data = bytes(self._out.data)
        self._out.data.clear()
        return data

    def heartbeat(self, running: bool = True) -> bytes:
        """A HEARTBEAT datagram: ACTIVE while running, POWEROFF to end the run."""
        self._mav.send(self._mav.heartbeat_encode(
            mavlink2.MAV_TYPE_GENERIC, mavlink2.MAV_AUTOPILOT_GENERIC,
            mavlink2.MAV_MODE_FLAG_HIL_ENABLED, 0,
            mavlink2.MAV_STATE_ACTIVE if running else mavlink2.MAV_STATE_POWEROFF))
        return self._take()

    def state(self, t_ns: int, cycle: int, x: np.ndarray, valid: bool,
              schedule: float | None) -> bytes:
        """The truth → flight datagram of one cycle (see the module docstring)."""
        if len(x) > MAX_STATE:
            raise ValueError(f"HIL state: {len(x)} measured values do not fit ODOMETRY "
                             f"(at most {MAX_STATE})")
        values = float32_list(x, MAX_STATE)
        if schedule is not None:
            self._mav.send(self._mav.named_value_float_encode(
                int(t_ns // 1_000_000) & 0xFFFFFFFF, SCHEDULE_NAME, float32_list([schedule], 1)[0]))
        self._mav.send(self._mav.odometry_encode(
            int(t_ns) // 1000, mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_LOCAL_NED,
            values[0], values[1], values[2], [1.0, 0.0, 0.0, 0.0], values[3], values[4],
            values[5], values[6], values[7], values[8], _UNKNOWN_COVARIANCE,
            _UNKNOWN_COVARIANCE, cycle % 256, 0, 100 if valid else 0))
        return self._take()

    def command(self, t_usec: int, u: np.ndarray) -> bytes:
        """The flight → truth datagram answering the state of time ``t_usec``."""
        self._mav.send(self._mav.hil_actuator_controls_encode(
            int(t_usec), float32_list(u, 16), mavlink2.MAV_MODE_FLAG_HIL_ENABLED, LOCKSTEP_FLAG))
        return self._take()

    def parse(self, datagram: bytes) -> list:
        """The well-formed MAVLink messages in ``datagram`` (bad frames dropped and counted)."""
        try:
            messages = self._rx.parse_buffer(bytes(datagram)) or []
        except Exception:                       # a robust parser should not raise; if it does,
            self.bad_frames += 1                 # the datagram is dropped like a bad frame
            self._rx = mavlink2.MAVLink(None)
            self._rx.robust_parsing = True
            return []
        good = []
        for m in messages:
            if m.get_type() == "BAD_DATA":
                self.bad_frames += 1
            else:
                good.append(m)
        return good

    def decode_state(self, messages: list, n: int) -> StateMessage | None:
        """The state in ``messages`` (None when the datagram holds no ODOMETRY)."""
        schedule = None
        state = None
        for m in messages:
            kind = m.get_type()
            if kind == "NAMED_VALUE_FLOAT" and m.name == SCHEDULE_NAME.decode():
                schedule = float(m.value)
            elif kind == "ODOMETRY":
                state = m
            elif kind != "HEARTBEAT":
                self.unexpected += 1
        if state is None:
            return None
        x = np.array([float(getattr(state, f)) for f in STATE_FIELDS[:n]])
        return StateMessage(int(state.time_usec), int(state.reset_counter), x,
                            state.quality > 0, schedule)


def is_poweroff(message) -> bool:
    """Whether ``message`` is the truth's end-of-run HEARTBEAT."""
    return (message.get_type() == "HEARTBEAT"
            and message.system_status == mavlink2.MAV_STATE_POWEROFF)

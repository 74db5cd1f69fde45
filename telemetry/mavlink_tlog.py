"""MAVLink 2 framing of commands, written as a .tlog (8-byte big-endian µs timestamp + frame).

Each command becomes one HIL_ACTUATOR_CONTROLS (id 93): ``controls[0:m]`` = the command in its
physical control units (not normalized to [−1, 1]; the others 0), ``mode`` = MAV_MODE_FLAG_HIL_ENABLED,
``flags`` = HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP when the run is in lockstep, ``time_usec`` = the
simulation time. A HEARTBEAT goes out at every whole simulated second. System/component ids are
configurable (default 1/1); the sequence number advances by one per frame (mod 256).

Payload floats are float32: a framed command differs from the float64 one by at most
2⁻²⁴ ≈ 6e-8 relative (measured in tests/test_mavlink.py). The v2 dialect module is imported
directly so that framing is MAVLink 2 whatever the environment says.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

LOCKSTEP_FLAG = mavlink2.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP


class _TlogFile:
    """File-like target of pymavlink's ``send``: prefixes each frame with the tlog timestamp."""

    def __init__(self, fh) -> None:
        self._fh = fh
        self.t_usec = 0
        self.frames = 0

    def write(self, frame: bytes) -> None:
        self._fh.write(struct.pack(">Q", self.t_usec) + bytes(frame))
        self.frames += 1


class MavlinkTlog:
    """Write commands as MAVLink 2 frames to a .tlog file.

    Parameters
    ----------
    path : path-like
    system_id, component_id : int
        MAVLink ids of the flight software (1–255).
    lockstep : bool
        Set the LOCKSTEP flag on every HIL_ACTUATOR_CONTROLS.
    """

    def __init__(self, path: str | os.PathLike[str], system_id: int = 1, component_id: int = 1,
                 lockstep: bool = False) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "wb")
        self._out = _TlogFile(self._fh)
        self._mav = mavlink2.MAVLink(self._out, srcSystem=system_id, srcComponent=component_id)
        self._flags = LOCKSTEP_FLAG if lockstep else 0
        self._next_heartbeat_s = 0

    def command(self, t_ns: int, u: np.ndarray) -> None:
        """Frame one command (and the HEARTBEAT when a whole simulated second is reached)."""
        t_usec = int(t_ns) // 1000
        self._out.t_usec = t_usec
        if t_ns >= self._next_heartbeat_s * 1_000_000_000:
            self._mav.send(self._mav.heartbeat_encode(
                mavlink2.MAV_TYPE_GENERIC, mavlink2.MAV_AUTOPILOT_GENERIC,
                mavlink2.MAV_MODE_FLAG_HIL_ENABLED, 0, mavlink2.MAV_STATE_ACTIVE))
            self._next_heartbeat_s = int(t_ns // 1_000_000_000) + 1
        controls = [0.0] * 16
        controls[: len(u)] = [float(v) for v in u[:16]]
        self._mav.send(self._mav.hil_actuator_controls_encode(
            t_usec, controls, mavlink2.MAV_MODE_FLAG_HIL_ENABLED, self._flags))

    @property
    def frames(self) -> int:
        """Frames written so far."""
        return self._out.frames

    def close(self) -> None:
        """Close the file."""
        self._fh.close()

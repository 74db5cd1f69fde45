"""MAVLink 2 framing of commands, to a .tlog file or a UDP peer.

Each command becomes one HIL_ACTUATOR_CONTROLS (id 93): ``controls[0:m]`` = the command in its
physical control units (not normalized to [−1, 1]; the others 0), ``mode`` = MAV_MODE_FLAG_HIL_ENABLED,
``flags`` = HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP when the run is in lockstep, ``time_usec`` = the
simulation time. A HEARTBEAT goes out at every whole simulated second. System/component ids are
configurable (default 1/1); the sequence number advances by one per frame (mod 256).

Outputs: ``tlog:PATH`` (8-byte big-endian µs timestamp + frame, repeated) or ``udp:HOST:PORT``
(one datagram per frame, non-blocking: a frame the socket cannot take is dropped and counted,
never waited for).

Payload floats are float32: a framed command differs from the float64 one by at most
2⁻²⁴ ≈ 6e-8 relative (measured in tests/test_mavlink.py). The v2 dialect module is imported
directly so that framing is MAVLink 2 whatever the environment says.
"""

from __future__ import annotations

import os
import socket
import struct
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

LOCKSTEP_FLAG = mavlink2.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP


def float32_list(values, size: int) -> list[float]:
    """``values`` padded with zeros to ``size`` and rounded to float32 (what a MAVLink float
    field holds); beyond the float32 range a value becomes ±inf instead of failing to pack."""
    out = np.zeros(size, dtype=np.float32)
    with np.errstate(over="ignore"):
        out[: min(len(values), size)] = np.asarray(values, dtype=np.float64)[:size]
    return out.astype(np.float64).tolist()


class TlogOutput:
    """Frames to a .tlog file, each prefixed by its timestamp (µs, big-endian)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "wb")
        self.t_usec = 0
        self.frames = 0
        self.dropped = 0

    def write(self, frame: bytes) -> None:
        self._fh.write(struct.pack(">Q", self.t_usec) + bytes(frame))
        self.frames += 1

    def close(self) -> None:
        self._fh.close()


class UdpOutput:
    """Frames as UDP datagrams to ``(host, port)``; never blocks (drops and counts instead)."""

    def __init__(self, host: str, port: int) -> None:
        self.address = (host, int(port))
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self.t_usec = 0
        self.frames = 0
        self.dropped = 0

    def write(self, frame: bytes) -> None:
        try:
            self._sock.sendto(bytes(frame), self.address)
            self.frames += 1
        except OSError:            # buffer full, no route, peer port closed (ICMP): drop
            self.dropped += 1

    def close(self) -> None:
        self._sock.close()


def parse_output(spec: str) -> tuple[str, str | tuple[str, int]]:
    """``"tlog:PATH"`` → ("tlog", PATH); ``"udp:HOST:PORT"`` → ("udp", (HOST, PORT)).

    Raises ValueError naming the bad spec and what is expected."""
    kind, _, target = spec.partition(":")
    if kind == "tlog" and target:
        return "tlog", target
    if kind == "udp":
        host, _, port = target.rpartition(":")
        if host and port.isdigit() and 0 < int(port) < 65536:
            import socket

            try:                    # an address no datagram can reach: refused, not dropped
                socket.getaddrinfo(host, int(port), type=socket.SOCK_DGRAM)
            except (OSError, UnicodeError) as exc:
                raise ValueError(f"--mavlink {spec!r}: the host {host!r} is not an address "
                                 f"this machine can send to ({getattr(exc, 'strerror', None) or exc})"
                                 ) from None
            return "udp", (host, int(port))
    raise ValueError(f"--mavlink {spec!r}: expected tlog:PATH or udp:HOST:PORT (port 1-65535)")


class CommandFramer:
    """Frame commands (and the 1 Hz HEARTBEAT) as MAVLink 2 onto an output.

    Parameters
    ----------
    output : TlogOutput or UdpOutput
    system_id, component_id : int
        MAVLink ids of the flight software (1–255).
    lockstep : bool
        Set the LOCKSTEP flag on every HIL_ACTUATOR_CONTROLS.
    """

    def __init__(self, output, system_id: int = 1, component_id: int = 1,
                 lockstep: bool = False) -> None:
        self.output = output
        self._mav = mavlink2.MAVLink(output, srcSystem=system_id, srcComponent=component_id)
        self._flags = LOCKSTEP_FLAG if lockstep else 0
        self._next_heartbeat_s = 0

    @classmethod
    def open(cls, spec: str, lockstep: bool = False) -> "CommandFramer":
        """A framer on the output named by ``spec`` (see :func:`parse_output`)."""
        kind, target = parse_output(spec)
        output = TlogOutput(target) if kind == "tlog" else UdpOutput(*target)
        return cls(output, lockstep=lockstep)

    def command(self, t_ns: int, u: np.ndarray) -> None:
        """Frame one command (and the HEARTBEAT when a whole simulated second is reached)."""
        t_usec = int(t_ns) // 1000
        self.output.t_usec = t_usec
        if t_ns >= self._next_heartbeat_s * 1_000_000_000:
            self._mav.send(self._mav.heartbeat_encode(
                mavlink2.MAV_TYPE_GENERIC, mavlink2.MAV_AUTOPILOT_GENERIC,
                mavlink2.MAV_MODE_FLAG_HIL_ENABLED, 0, mavlink2.MAV_STATE_ACTIVE))
            self._next_heartbeat_s = int(t_ns // 1_000_000_000) + 1
        self._mav.send(self._mav.hil_actuator_controls_encode(
            t_usec, float32_list(u, 16), mavlink2.MAV_MODE_FLAG_HIL_ENABLED, self._flags))

    @property
    def frames(self) -> int:
        """Frames sent so far."""
        return self.output.frames

    @property
    def dropped(self) -> int:
        """Frames the output could not take (UDP only)."""
        return self.output.dropped

    def close(self) -> None:
        """Close the output."""
        self.output.close()

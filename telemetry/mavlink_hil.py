"""MAVLink 2 messages of the two-process HIL mode: state from the truth, commands from the flight.

Two wires (``wire``; both sides must use the same one, and say which in every HEARTBEAT's
``custom_mode``: :data:`WIRE_IDS`, with :data:`REALTIME_BIT` set by a side that runs realtime,
for the two pacings must agree too):

``"float64"`` (the default): thetad's own dialect (``telemetry/dialect/thetad_hil.xml``,
generated with pymavlink's mavgen), everything at full precision, so that a HIL run is the
in-process run bit for bit. Truth → flight, one datagram per cycle: THETAD_STATE (55000) per
vehicle: ``time_usec``, ``cycle``, ``vehicle``, the measured vector in ``values[0:count]``
(at most :data:`MAX_STATE_FLOAT64`), ``schedule`` (NaN when the plant is scheduled on time),
``valid``. Flight → truth: THETAD_COMMAND (55001) per vehicle, ``controls[0:count]`` with the
``time_usec`` of the state it answers.

``"float32"``: the standard common messages, as a bench whose wire is narrower carries them.
Truth → flight: NAMED_VALUE_FLOAT (251) ``name = "schedule"`` (only for plants scheduled on a
state variable), then ODOMETRY (331): ``time_usec`` = cycle time (µs), the measured vector in
``x, y, z, vx, vy, vz, rollspeed, pitchspeed, yawspeed`` (at most :data:`MAX_STATE` values,
unused fields 0), ``q`` = identity, both covariances unknown (first element NaN, as the
message definition asks), ``frame_id`` = MAV_FRAME_LOCAL_NED, ``quality`` = 100 for a valid
frame and 0 for an invalid one, ``reset_counter`` = the cycle number mod 256. Flight → truth:
HIL_ACTUATOR_CONTROLS (93) with ``time_usec`` of the state it answers, the command in
``controls[0:m]`` (physical units), the LOCKSTEP flag set. All payload floats are float32: the
flight software computes on the float32-rounded state and the truth integrates the
float32-rounded command (docs/telemetry.md gives the measured effect); a value beyond the
float32 range is sent as ±inf (the flight side then holds: invalid input).

Both wires: HEARTBEAT (system status ACTIVE while running; POWEROFF from the truth ends the run).

Trust (docs/reliability.md): every datagram is parsed on its own (a frame never spans two
datagrams: the bytes a datagram leaves unparsed are dropped, counted as a partial frame);
messages from another system id than the peer's are dropped and counted; with a shared key
(:func:`load_key`) every frame is MAVLink 2 signed and unsigned or badly signed ones are dropped.
An abort is its own message: STATUSTEXT (critical) with the reason, then a HEARTBEAT with
MAV_STATE_FLIGHT_TERMINATION; either side exits non-zero on it.

Signing (:class:`SignedStreams`, as MAVLink 2 signing intends): each side signs with the current
time (10-µs ticks since 2015) and accepts a signed frame only when its signature is the key's,
its timestamp is newer than the last one of its stream (link, system, component), and a new
stream starts no earlier than this side's own session began (less :data:`CLOCK_SKEW_S`): a
frame captured in an earlier session and replayed is refused (``dropped.before_session``); a
duplicate or an old frame of this session is dropped as ``replayed_or_duplicate`` (a benign
UDP duplicate is one), neither counted as a bad frame.

System ids: truth 1, flight 2 (component 1 on both).
"""

from __future__ import annotations

import hashlib
import math
import os
import time
from collections import Counter
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from telemetry.dialect import thetad_hil as dialect64
from telemetry.mavlink_commands import LOCKSTEP_FLAG, float32_list

#: ODOMETRY fields that carry the measured vector, in order (the float32 wire).
STATE_FIELDS = ("x", "y", "z", "vx", "vy", "vz", "rollspeed", "pitchspeed", "yawspeed")
MAX_STATE = len(STATE_FIELDS)
#: measured values and controls a THETAD_STATE and a THETAD_COMMAND carry (the float64 wire)
MAX_STATE_FLOAT64, MAX_CONTROLS_FLOAT64 = 16, 8
#: the wires, and the id each side's HEARTBEAT carries in ``custom_mode``
WIRE_IDS = {"float32": dialect64.THETAD_WIRE_FLOAT32, "float64": dialect64.THETAD_WIRE_FLOAT64}
WIRES = tuple(WIRE_IDS)


def dialect_of(wire: str):
    """The generated MAVLink module ``wire`` speaks: thetad's (float64) or common (float32)."""
    if wire not in WIRE_IDS:
        raise ValueError(f"--wire {wire!r}: expected one of {list(WIRES)}")
    return dialect64 if wire == "float64" else mavlink2


def wire_limits(wire: str) -> tuple[int, int]:
    """(measured values, controls) one vehicle's frame and command carry on ``wire``."""
    return (MAX_STATE_FLOAT64, MAX_CONTROLS_FLOAT64) if wire == "float64" else (MAX_STATE, 16)


#: the HEARTBEAT ``custom_mode`` bit that says its sender runs realtime (not lockstep)
REALTIME_BIT = 1 << 8


def wire_of(message) -> str | None:
    """The wire a HEARTBEAT says its sender uses (None: not a HEARTBEAT, or an id unknown)."""
    if message.get_type() != "HEARTBEAT":
        return None
    mode = int(message.custom_mode) & ~REALTIME_BIT
    return next((w for w, i in WIRE_IDS.items() if i == mode), None)


def pacing_of(message) -> str | None:
    """The pacing a HEARTBEAT says its sender runs ("realtime" or "lockstep"; None: not a
    HEARTBEAT)."""
    if message.get_type() != "HEARTBEAT":
        return None
    return "realtime" if int(message.custom_mode) & REALTIME_BIT else "lockstep"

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
    #: the cycle number (mod 256 on the float32 wire)
    cycle: int
    x: np.ndarray
    valid: bool
    schedule: float | None


#: Seconds from the Unix epoch to the MAVLink signing epoch (2015-01-01 00:00 UTC).
_SIGNING_EPOCH_S = 1420070400

#: The clock difference tolerated between the two sides' signing timestamps, s: a new stream
#: may start this much before this side's session did (two machines' clocks; loopback: 0).
CLOCK_SKEW_S = 1.0

#: MAVLink 2's incompatibility flag of a signed frame, and its signature block's length.
_SIGNED_FLAG = 0x01
_SIGNATURE_LEN = 13


def signing_now() -> int:
    """The current time as a MAVLink 2 signing timestamp (10-µs ticks since 2015-01-01 UTC)."""
    return int((time.time() - _SIGNING_EPOCH_S) * 1e5)


class SignedStreams:
    """The receiving side of MAVLink 2 signing, per the protocol's rules, with this side's
    session as the floor of every new stream.

    Parameters
    ----------
    key : bytes
        The 32-byte shared key.
    session_start : int
        The session's start as a signing timestamp (:func:`signing_now` when this side came up).
    skew_s : float
        How much earlier than ``session_start`` a new stream may start.
    """

    def __init__(self, key: bytes, session_start: int, skew_s: float = CLOCK_SKEW_S) -> None:
        self.key = key
        self.floor = session_start - int(skew_s * 1e5)
        self.last: dict[tuple[int, int, int], int] = {}

    def verdict(self, message) -> str | None:
        """None when ``message`` is to be taken, else why not: ``unsigned``, ``bad_signature``,
        ``replayed_or_duplicate`` (not newer than its stream's last) or ``before_session``."""
        header = message.get_header()
        buf = bytes(message.get_msgbuf())
        if not header.incompat_flags & _SIGNED_FLAG or len(buf) < _SIGNATURE_LEN:
            return "unsigned"
        if hashlib.sha256(self.key + buf[:-6]).digest()[:6] != buf[-6:]:
            return "bad_signature"
        stamp = int.from_bytes(buf[-12:-6], "little")
        stream = (buf[-13], header.srcSystem, header.srcComponent)
        last = self.last.get(stream)
        if last is None and stamp < self.floor:
            return "before_session"
        if last is not None and stamp <= last:
            return "replayed_or_duplicate"
        self.last[stream] = stamp
        return None


def load_key(path: str | os.PathLike[str]) -> bytes:
    """The 32-byte MAVLink 2 signing key of a key file: SHA-256 of the file's bytes (any
    passphrase or random file; both processes read the same file).

    Raises
    ------
    ValueError
        When the file cannot be read or is empty.
    """
    try:
        from pathlib import Path

        data = Path(path).read_bytes()
    except OSError as exc:
        raise ValueError(f"--mavlink-key {path}: unreadable ({exc.strerror or exc})") from None
    if not data:
        raise ValueError(f"--mavlink-key {path}: the key file is empty")
    return hashlib.sha256(data).digest()


class HilCodec:
    """Encode and parse the HIL messages of one side of the link.

    Parameters
    ----------
    system_id : int
        This side's MAVLink system id (:data:`SIM_SYSTEM_ID` or :data:`FSW_SYSTEM_ID`).
    peer_system : int, optional
        The only system id accepted from the other side (default: the other of the two).
    key : bytes, optional
        A 32-byte signing key (:func:`load_key`): every frame sent is signed, and only frames
        signed with it are accepted.

    Parsing is robust: a corrupted, partial, foreign or (with a key) unsigned frame is dropped
    and counted in :attr:`dropped` by reason, never raised; :attr:`bad_frames` counts the
    corrupted and badly signed ones; messages of other types are counted in :attr:`unexpected`.
    """

    def __init__(self, system_id: int, peer_system: int | None = None,
                 key: bytes | None = None, session_start: int | None = None,
                 wire: str = "float64", realtime: bool = False) -> None:
        self._dialect = dialect_of(wire)
        #: what the link carries: "float64" (thetad's dialect) or "float32" (common messages)
        self.wire = wire
        #: whether this side runs realtime (said in its HEARTBEAT, :data:`REALTIME_BIT`)
        self.realtime = bool(realtime)
        self._out = _Buffer()
        self._mav = self._dialect.MAVLink(self._out, srcSystem=system_id, srcComponent=1)
        self.peer_system = (peer_system if peer_system is not None else
                            FSW_SYSTEM_ID if system_id == SIM_SYSTEM_ID else SIM_SYSTEM_ID)
        self.key = key
        self._rx = self._receiver()
        #: the signatures of what arrives (None: an unsigned link)
        self.streams = None if key is None else SignedStreams(
            key, signing_now() if session_start is None else session_start)
        if key is not None:
            sign = self._mav.signing
            sign.secret_key = key
            sign.link_id = 0
            sign.sign_outgoing = True
            sign.timestamp = signing_now()
        self.bad_frames = 0
        self.unexpected = 0
        self.dropped: Counter[str] = Counter()

    def _receiver(self):
        rx = self._dialect.MAVLink(None)   # signatures are checked by self.streams, which
        rx.robust_parsing = True           # outlives a parser reset
        return rx

    def _send(self, message) -> None:
        """Send ``message``, signed with the current time when the link is signed."""
        if self.key is not None:
            sign = self._mav.signing
            sign.timestamp = max(sign.timestamp, signing_now())
        self._mav.send(message)

    def _take(self) -> bytes:
        data = bytes(self._out.data)
        self._out.data.clear()
        return data

    def heartbeat(self, running: bool = True) -> bytes:
        """A HEARTBEAT datagram: ACTIVE while running, POWEROFF to end the run."""
        self._send(self._mav.heartbeat_encode(
            mavlink2.MAV_TYPE_GENERIC, mavlink2.MAV_AUTOPILOT_GENERIC,
            mavlink2.MAV_MODE_FLAG_HIL_ENABLED,
            WIRE_IDS[self.wire] | (REALTIME_BIT if self.realtime else 0),
            mavlink2.MAV_STATE_ACTIVE if running else mavlink2.MAV_STATE_POWEROFF))
        return self._take()

    def state(self, t_ns: int, cycle: int, x: np.ndarray, valid: bool,
              schedule: float | None) -> bytes:
        """The truth → flight datagram of one cycle (see the module docstring)."""
        return self.states(t_ns, cycle, [(x, valid, schedule)])

    def states(self, t_ns: int, cycle: int, frames) -> bytes:
        """The truth → flight datagram of one cycle with every vehicle's frame, ``frames`` =
        [(x, valid, schedule)] in the vehicles' order (the float32 wire: one vehicle)."""
        if self.wire == "float32":
            if len(frames) != 1:
                raise ValueError(f"HIL state: the float32 wire carries one vehicle, not "
                                 f"{len(frames)} (use the float64 wire)")
            return self._state32(t_ns, cycle, *frames[0])
        for vehicle, (x, valid, schedule) in enumerate(frames):
            if len(x) > MAX_STATE_FLOAT64:
                raise ValueError(f"HIL state: {len(x)} measured values do not fit THETAD_STATE "
                                 f"(at most {MAX_STATE_FLOAT64})")
            values = [float(v) for v in x] + [0.0] * (MAX_STATE_FLOAT64 - len(x))
            self._send(self._mav.thetad_state_encode(
                int(t_ns) // 1000, math.nan if schedule is None else float(schedule), values,
                int(cycle) & 0xFFFFFFFF, vehicle, len(x), 1 if valid else 0))
        return self._take()

    def _state32(self, t_ns: int, cycle: int, x: np.ndarray, valid: bool,
                 schedule: float | None) -> bytes:
        """One vehicle's frame as NAMED_VALUE_FLOAT and ODOMETRY (the float32 wire)."""
        if len(x) > MAX_STATE:
            raise ValueError(f"HIL state: {len(x)} measured values do not fit ODOMETRY "
                             f"(at most {MAX_STATE})")
        values = float32_list(x, MAX_STATE)
        if schedule is not None:
            self._send(self._mav.named_value_float_encode(
                int(t_ns // 1_000_000) & 0xFFFFFFFF, SCHEDULE_NAME, float32_list([schedule], 1)[0]))
        self._send(self._mav.odometry_encode(
            int(t_ns) // 1000, mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_LOCAL_NED,
            values[0], values[1], values[2], [1.0, 0.0, 0.0, 0.0], values[3], values[4],
            values[5], values[6], values[7], values[8], _UNKNOWN_COVARIANCE,
            _UNKNOWN_COVARIANCE, cycle % 256, 0, 100 if valid else 0))
        return self._take()

    def command(self, t_usec: int, u: np.ndarray) -> bytes:
        """The flight → truth datagram answering the state of time ``t_usec``."""
        return self.commands(t_usec, [u])

    def commands(self, t_usec: int, us) -> bytes:
        """The flight → truth datagram answering the state of time ``t_usec`` with every
        vehicle's command, ``us`` in the vehicles' order (the float32 wire: one vehicle)."""
        if self.wire == "float32":
            self._send(self._mav.hil_actuator_controls_encode(
                int(t_usec), float32_list(us[0], 16), mavlink2.MAV_MODE_FLAG_HIL_ENABLED,
                LOCKSTEP_FLAG))
            return self._take()
        for vehicle, u in enumerate(us):
            controls = [float(v) for v in u] + [0.0] * (MAX_CONTROLS_FLOAT64 - len(u))
            self._send(self._mav.thetad_command_encode(int(t_usec), controls, vehicle, len(u)))
        return self._take()

    def decode_commands(self, messages: list, t_usec: int, m: int) -> list[np.ndarray] | None:
        """The commands (one per vehicle, in order) answering time ``t_usec`` in ``messages``,
        or None when they are not all there (older answers are skipped)."""
        if self.wire == "float32":
            for msg in messages:
                if msg.get_type() == "HIL_ACTUATOR_CONTROLS" and msg.time_usec == t_usec:
                    return [np.array(msg.controls[:m], dtype=float)]
            return None
        found = {}
        for msg in messages:
            if (msg.get_type() == "THETAD_COMMAND" and msg.time_usec == t_usec
                    and msg.count == m):
                found[int(msg.vehicle)] = np.array(msg.controls[:m], dtype=float)
        if not found or sorted(found) != list(range(len(found))):
            return None
        return [found[i] for i in range(len(found))]

    def abort(self, reason: str) -> bytes:
        """The abort datagram: STATUSTEXT (critical) with ``reason``, then a HEARTBEAT with
        MAV_STATE_FLIGHT_TERMINATION."""
        self._send(self._mav.statustext_encode(
            mavlink2.MAV_SEVERITY_CRITICAL, ("abort: " + reason)[:50].encode()))
        self._send(self._mav.heartbeat_encode(
            mavlink2.MAV_TYPE_GENERIC, mavlink2.MAV_AUTOPILOT_GENERIC,
            mavlink2.MAV_MODE_FLAG_HIL_ENABLED, 0, mavlink2.MAV_STATE_FLIGHT_TERMINATION))
        return self._take()

    def parse(self, datagram: bytes) -> list:
        """The well-formed messages of the peer in ``datagram``, the datagram parsed on its own:
        corrupted, badly signed, partial and foreign frames are dropped and counted."""
        rx = self._rx
        rx.buf, rx.buf_index = bytearray(), 0          # nothing carried over from before
        try:
            messages = rx.parse_buffer(bytes(datagram)) or []
        except Exception:                       # a robust parser should not raise; if it does,
            self.bad_frames += 1                 # the datagram is dropped like a bad frame
            self.dropped["bad_frame"] += 1
            self._rx = self._receiver()
            return []
        if rx.buf_len() > 0:                    # a frame cut off by the datagram's end
            self.dropped["partial_frame"] += 1   # (dropped with the buffer, next datagram)
        good = []
        for m in messages:
            if m.get_type() == "BAD_DATA":
                self.bad_frames += 1
                self.dropped["bad_frame"] += 1
            elif m.get_srcSystem() != self.peer_system or m.get_srcComponent() != 1:
                self.dropped["foreign_system"] += 1
            elif self.streams is not None and (why := self.streams.verdict(m)) is not None:
                if why in ("unsigned", "bad_signature"):
                    self.bad_frames += 1
                    self.dropped["bad_frame"] += 1
                else:
                    self.dropped[why] += 1
            else:
                good.append(m)
        return good

    def decode_states(self, messages: list, n: int) -> list[StateMessage] | None:
        """Every vehicle's state in ``messages``, in the vehicles' order (None when the
        datagram holds none; the float32 wire: the one ODOMETRY's)."""
        if self.wire == "float32":
            one = self._decode32(messages, n)
            return None if one is None else [one]
        states: dict[int, StateMessage] = {}
        for msg in messages:
            kind = msg.get_type()
            if kind == "THETAD_STATE":
                schedule = None if math.isnan(msg.schedule) else float(msg.schedule)
                x = np.array(msg.values[:min(int(msg.count), n)], dtype=float)
                if msg.count != n:                  # a frame for another plant: unusable
                    x = np.full(n, np.nan)
                states[int(msg.vehicle)] = StateMessage(int(msg.time_usec), int(msg.cycle), x,
                                                        msg.valid > 0 and msg.count == n,
                                                        schedule)
            elif kind != "HEARTBEAT":
                self.unexpected += 1
        if not states:
            return None
        if sorted(states) != list(range(len(states))):
            return None
        return [states[i] for i in range(len(states))]

    def decode_state(self, messages: list, n: int) -> StateMessage | None:
        """The (one vehicle's) state in ``messages`` (None when the datagram holds none)."""
        states = self.decode_states(messages, n)
        return None if states is None else states[0]

    def _decode32(self, messages: list, n: int) -> StateMessage | None:
        """The state in ``messages`` of the float32 wire (None without an ODOMETRY)."""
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


def is_heartbeat(message) -> bool:
    """Whether ``message`` is a running HEARTBEAT (what opens a session; not POWEROFF nor an
    abort's FLIGHT_TERMINATION)."""
    return (message.get_type() == "HEARTBEAT"
            and message.system_status == mavlink2.MAV_STATE_ACTIVE)


def is_poweroff(message) -> bool:
    """Whether ``message`` is the truth's end-of-run HEARTBEAT."""
    return (message.get_type() == "HEARTBEAT"
            and message.system_status == mavlink2.MAV_STATE_POWEROFF)


def abort_reason(messages: list) -> str | None:
    """The reason of an abort datagram (:meth:`HilCodec.abort`), or None when it is not one."""
    if not any(m.get_type() == "HEARTBEAT"
               and m.system_status == mavlink2.MAV_STATE_FLIGHT_TERMINATION for m in messages):
        return None
    texts = [m.text for m in messages if m.get_type() == "STATUSTEXT"]
    text = texts[0] if texts else "abort: (no reason given)"
    return text.removeprefix("abort: ")

"""The two-process HIL-style mode: truth and flight software in separate processes, MAVLink over UDP.

The truth side (``thetad hil-sim``) owns the truth, sensor and actuator models. Each cycle it
sends the sensor frame as one datagram (:mod:`telemetry.mavlink_hil`) and waits, in lockstep, for
the command that answers that frame's time; a missing answer is re-requested by re-sending the
same frame (up to ``retries`` times, each waiting ``timeout_s``), then the run is aborted with
:class:`~sim.engine.links.LockstepTimeout`. The flight side (``thetad hil-fsw``) boots its flight
software from the gain-table file, answers every new frame with one command, answers a repeated
frame with the command it already computed (it never steps twice for one frame), ignores frames
older than the last, and stops on the truth's POWEROFF heartbeat or after ``idle_timeout_s``
without a frame. What crosses the link is float64 (``wire = "float64"``, thetad's MAVLink
dialect: a HIL run is the in-process run bit for bit) or float32 (the standard messages).

:class:`FlightServer` is the flight side without its socket, so that the same exchange runs
in-process (:class:`LoopbackLink`, the reference of a two-process run, with its wire's rounding) and over UDP
(:class:`UdpLink`). On the truth side, :class:`MavlinkLink` is the engine's link
(:class:`sim.engine.loop.Link`) over either transport: the HIL truth side is the one cycle
engine with another link.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from config.assembly import build_flight
from config.plan import RunPlan, plan_of
from config.scenario import Scenario
from fsw.errors import ConfigError
from fsw.executive.segment import FlightSegment
from fsw.gains.match import load_matching
from fsw.runtime.heap import frozen_heap
from fsw.interfaces import ActuatorCommand, SensorFrame
from sim.engine import hil_policy
from sim.engine.costs import cost_terms_of
from sim.engine.links import LockstepTimeout
from sim.engine.loop import run_loop
from sim.engine.log_rows import flight_row, observed_row
from sim.engine.vehicles import vehicles_of
from sim.environment.faults import FaultPlan
from telemetry.run_end import ending, ending_of
from telemetry.mavlink_hil import (FSW_SYSTEM_ID, SIM_SYSTEM_ID, HilCodec, abort_reason,
                                   is_heartbeat, is_poweroff, load_key, wire_limits, wire_of)

#: vehicles one datagram carries (a signed THETAD_STATE is 176 bytes; a UDP datagram on a
#: 1500-byte Ethernet path holds 1472)
MAX_VEHICLES = 8


class HilAborted(LockstepTimeout):
    """A HIL run was aborted (by this side or the other); ``stats`` has the counts so far."""

    def __init__(self, reason: str, stats: dict | None = None) -> None:
        super().__init__(reason)
        self.stats = stats or {}


class FlightServer:
    """The flight side of the link: one datagram in, at most one datagram out.

    Parameters
    ----------
    segment : FlightSegment
        The flight software: one vehicle's, or a formation's (every follower's, one datagram
        carrying every observed vehicle's frame and every follower's command).
    n_measured : int
        Length of the measured vector the plant expects (each vehicle's).
    key : bytes, optional
        The MAVLink 2 signing key (only signed frames are taken).
    needs_schedule : bool
        The plant is scheduled on a measured variable: a frame set without its schedule value
        is incomplete and never stepped on.

    Nothing is acted on before the session opens, with the truth's first running HEARTBEAT
    (frames, POWEROFF and aborts before it are dropped as ``before_handshake``). A frame is
    stepped on only when it is the next cycle's (its time one period after the last, or 0 at
    the start); the same time again is answered with the command already
    computed (re-signed), an older one is stale, a time further ahead is refused. Everything
    dropped is counted (:meth:`stats`) and, with a flight log, logged as a ``link`` event.
    """

    def __init__(self, segment: FlightSegment, n_measured: int, log=None,
                 key: bytes | None = None, needs_schedule: bool = False,
                 wire: str = "float64") -> None:
        self.segment = segment
        #: the first commanded vehicle's executive (a one-vehicle run's own)
        self.executive = executive = segment.executives[segment.controlled[0]]
        self.n = n_measured
        #: the flight recorder (:class:`telemetry.log_writer.InlineLog`), or None
        self.log = log
        self.codec = HilCodec(FSW_SYSTEM_ID, key=key, wire=wire)
        self.needs_schedule = needs_schedule
        self.period_usec = executive.scheduler.base_tick_ns // 1000
        self.finished = False
        #: whether the truth's running heartbeat has opened the session: until it has, every
        #: frame, POWEROFF and abort is dropped (``before_handshake``), never acted on
        self.session_open = False
        self.aborted: str | None = None
        self.counts: Counter[str] = Counter()
        self._last_t_usec = -1
        self._last_u: list[np.ndarray] | None = None

    def drop(self, reason: str, t_usec: int | None = None) -> None:
        """Count a dropped frame by ``reason`` (and log it as a ``link`` event)."""
        self.codec.dropped[reason] += 1
        if self.log is not None:
            cycle = self.counts["cycles"]
            self.log.event(None, cycle, max(self._last_t_usec, 0) * 1000, "link",
                                 f"dropped: {reason}" + ("" if t_usec is None
                                                          else f" (time_usec {t_usec})"))

    def handle(self, datagram: bytes) -> bytes | None:
        """Process one datagram from the truth; return the reply to send (or None)."""
        before = Counter(self.codec.dropped)
        messages = self.codec.parse(datagram)
        if self.log is not None and self.codec.dropped != before:
            grown = sorted((self.codec.dropped - before).items())
            self.log.event(None, self.counts["cycles"], max(self._last_t_usec, 0) * 1000, "link",
                           "dropped: " + ", ".join(f"{k} {v}" for k, v in grown))
        if not self.session_open:
            heartbeat = next((m for m in messages if is_heartbeat(m)), None)
            if heartbeat is None:
                if messages:
                    self.drop("before_handshake")
                return None
            theirs = wire_of(heartbeat)
            if theirs != self.codec.wire:    # the two sides must read the same wire
                self.finished = True
                self.aborted = (f"the truth sends the {theirs or 'unknown'} wire, this flight "
                                f"process reads {self.codec.wire} (--wire)")
                return self.codec.abort(f"wire: truth {theirs}, flight {self.codec.wire}")
            self.session_open = True         # the truth's heartbeat: the session begins
        reason = abort_reason(messages)
        if reason is not None:
            self.finished, self.aborted = True, f"the truth aborted: {reason}"
            return None
        if any(is_poweroff(m) for m in messages):
            self.finished = True
            return None
        states = self.codec.decode_states(messages, self.n)
        if states is None:
            if any(m.get_type() == "HEARTBEAT" for m in messages):
                self.counts["heartbeats"] += 1
                return self.codec.heartbeat()
            return None
        state = states[0]
        if (len(states) != len(self.segment.observed)
                or any(s.t_usec != state.t_usec for s in states)
                or (self.needs_schedule and any(s.schedule is None for s in states))):
            self.drop("incomplete_frame_set", state.t_usec)
            return None
        if state.t_usec == self._last_t_usec:
            self.counts["repeated_frames"] += 1
            return self.codec.commands(state.t_usec, self._last_u)
        if state.t_usec < self._last_t_usec:
            self.counts["stale_frames"] += 1
            return None
        expected = 0 if self._last_t_usec < 0 else self._last_t_usec + self.period_usec
        if state.t_usec != expected:
            self.drop("unexpected_time", state.t_usec)
            return None
        frames = {name: SensorFrame(s.t_usec * 1000, s.x, s.valid, s.schedule)
                  for name, s in zip(self.segment.observed, states)}
        commands = self.segment.step(frames)
        controlled = self.segment.controlled
        if self.log is not None:                # the flight recorder: what it saw and did
            k = self.counts["cycles"]
            for v in self.segment.observed:
                self.log.row(flight_row(frames[v], commands[v],
                                        self.segment.executives[v].last_record, v)
                             if v in commands else observed_row(v, k, frames[v]))
        self.counts["cycles"] += 1
        self._last_t_usec = state.t_usec
        self._last_u = [commands[v].u for v in controlled]
        return self.codec.commands(state.t_usec, self._last_u)

    def stats(self) -> dict:
        """Counters and the control step's timing on the flight side (every vehicle's)."""
        step_us = np.concatenate([self.segment.executives[v].records.column("step_ns")
                                  for v in self.segment.controlled]).astype(float) / 1e3
        timing = ({"step_median_us": float(np.median(step_us)),
                   "step_p99_us": float(np.percentile(step_us, 99)),
                   "step_max_us": float(step_us.max())} if step_us.size else {})
        return {"cycles": self.counts["cycles"], "repeated_frames": self.counts["repeated_frames"],
                "stale_frames": self.counts["stale_frames"], "bad_frames": self.codec.bad_frames,
                "unexpected_messages": self.codec.unexpected,
                "dropped": dict(sorted(self.codec.dropped.items())),
                "aborted": self.aborted, **timing}


class LoopbackLink:
    """The truth's side of the link to a :class:`FlightServer` in this process (no socket)."""

    def __init__(self, server: FlightServer) -> None:
        self.server = server
        self._reply: bytes | None = None

    def send(self, datagram: bytes) -> None:
        self._reply = self.server.handle(datagram)

    def recv(self, timeout_s: float) -> bytes | None:
        reply, self._reply = self._reply, None
        return reply

    def close(self) -> None:
        pass


class UdpLink:
    """The truth's side of the link to a flight process at ``(host, port)``."""

    def __init__(self, host: str, port: int) -> None:
        self.address = (host, int(port))
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.connect(self.address)
        except OSError as exc:                  # an unknown host name, an unusable address
            self._sock.close()
            raise ConfigError(f"--connect {host}:{port}: {exc.strerror or exc}") from None

    def send(self, datagram: bytes) -> None:
        try:
            self._sock.send(datagram)
        except OSError:                 # the peer's port is closed (ICMP): like a lost datagram
            pass

    def recv(self, timeout_s: float) -> bytes | None:
        self._sock.settimeout(max(timeout_s, 1e-6))
        t0 = time.monotonic()
        try:
            return self._sock.recv(65536)
        except socket.timeout:
            return None
        except ConnectionRefusedError:          # nothing listens yet: wait out the timeout,
            time.sleep(max(0.0, timeout_s - (time.monotonic() - t0)))   # do not spin
            return None

    def close(self) -> None:
        self._sock.close()


@dataclass
class HilRun:
    """What the truth side of a HIL run measured (arrays over cycles)."""

    t_ns: np.ndarray
    x: np.ndarray
    u: np.ndarray
    state_cost: float
    control_cost: float
    terminal_cost: float
    outcome: dict
    x_final: np.ndarray
    wall_s: float
    rtt_ns: np.ndarray
    retransmits: int
    bad_frames: int
    flight: dict = field(default_factory=dict)
    outcome_kind: str = "final_state"
    truth_path: str = "numpy"
    #: a formation's outcome per follower (empty: one vehicle)
    by_vehicle: dict = field(default_factory=dict)

    @property
    def cost(self) -> float:
        """J (a formation's: summed over the followers)."""
        return self.terminal_cost + self.state_cost + self.control_cost

    def link_stats(self) -> dict:
        """``cycles_per_s``, round-trip ``rtt_median_us``/``rtt_p99_us``/``rtt_max_us``, …"""
        rtt = self.rtt_ns.astype(float) / 1e3
        cycles = int(self.u.shape[0])
        return {"cycles": cycles, "wall_s": self.wall_s,
                "cycles_per_s": cycles / self.wall_s if self.wall_s > 0 else 0.0,
                "rtt_median_us": float(np.median(rtt)) if rtt.size else 0.0,
                "rtt_p99_us": float(np.percentile(rtt, 99)) if rtt.size else 0.0,
                "rtt_max_us": float(rtt.max()) if rtt.size else 0.0,
                "retransmits": self.retransmits, "bad_frames": self.bad_frames}


def check_hil_scenario(scenario: Scenario, wire: str = "float64") -> RunPlan:
    """The run's plan (:func:`config.plan.plan_of`), after refusing, before anything starts, a
    scenario the HIL link (its ``wire``) cannot carry."""
    plan = plan_of(scenario)
    if len(plan.vehicles) > 1 and wire != "float64":
        raise ConfigError(f"scenario '{scenario.cfg.scenario}': the {wire} wire carries one "
                          f"vehicle; a formation's HIL run takes --wire float64")
    if len(plan.vehicles) > MAX_VEHICLES:
        raise ConfigError(f"scenario '{scenario.cfg.scenario}': {len(plan.vehicles)} vehicles; "
                          f"one datagram carries at most {MAX_VEHICLES} frames")
    n, m = plan.measured_size, plan.plant.m
    most, controls = wire_limits(wire)
    message = "THETAD_STATE" if wire == "float64" else "ODOMETRY"
    if n > most:
        raise ConfigError(f"scenario '{scenario.cfg.scenario}': {n} measured values do not fit "
                          f"one {message} message (at most {most} on the {wire} wire)"
                          + ("; --wire float64 carries up to 16" if wire == "float32" else ""))
    if m > controls:
        raise ConfigError(f"scenario '{scenario.cfg.scenario}': {m} controls do not fit one "
                          f"command (at most {controls} on the {wire} wire)")
    if any(f.get("kind") == "cpu_overload" for f in scenario.cfg.faults):
        raise ConfigError("key 'faults': cpu_overload cannot be injected into the flight "
                          "process of a HIL run")
    period_ns = plan.clock.period_ns
    if period_ns % 1000:
        raise ConfigError(f"key 'rate': a period of {period_ns} ns is not a whole number of µs, "
                          f"which MAVLink time stamps need")
    return plan


class MavlinkLink:
    """The engine's link to a flight side behind a datagram transport (:class:`LoopbackLink`
    or :class:`UdpLink`): each cycle's frame goes out (THETAD_STATE, or ODOMETRY on the float32 wire), the answering
    HIL_ACTUATOR_CONTROLS comes back; a missing answer is re-requested by re-sending the frame
    (re-encoded, so a signed frame gets a fresh signature) ``retries`` times, ``timeout_s``
    each, then the run is aborted. An abort from the flight side aborts the run at once."""

    def __init__(self, transport, m: int, timeout_s: float = hil_policy.TIMEOUT_S,
                 retries: int = hil_policy.RETRIES, key: bytes | None = None,
                 wire: str = "float64", observed: Sequence = (None,),
                 controlled: Sequence = (None,)) -> None:
        self.transport = transport
        self.m = m
        #: the vehicles whose frames go out and those whose commands come back, in order
        self.observed, self.controlled = tuple(observed), tuple(controlled)
        self.timeout_s = timeout_s
        self.retries = retries
        self.codec = HilCodec(SIM_SYSTEM_ID, key=key, wire=wire)
        self.rtt_ns: list[int] = []
        self.retransmits = 0
        self._recent: deque[int] = deque(maxlen=hil_policy.RTT_WINDOW)

    def _wait_s(self, attempt: int) -> float:
        """The wait of re-send ``attempt`` (0: the first send): :mod:`sim.engine.hil_policy`."""
        if self._recent:
            base = max(hil_policy.MIN_WAIT_S,
                       hil_policy.RTT_FACTOR * float(np.median(self._recent)) / 1e9)
        else:
            base = self.timeout_s
        return min(self.timeout_s, base * 2.0 ** attempt)

    def handshake(self, handshake_s: float) -> None:
        """Wait for the flight side's heartbeat (raises :class:`LockstepTimeout`)."""
        _handshake(self.transport, self.codec, handshake_s)

    def exchange(self, frames, k: int) -> dict:
        t_k = frames[self.observed[0]].t_ns
        sent = [(frames[v].x, frames[v].valid, frames[v].schedule) for v in self.observed]
        t0 = time.perf_counter_ns()
        for attempt in range(self.retries + 1):
            self.transport.send(self.codec.states(t_k, k, sent))
            us = _await_command(self.transport, self.codec, t_k // 1000, self.m,
                                len(self.controlled), self._wait_s(attempt))
            if us is not None:
                break
            if attempt < self.retries:
                self.retransmits += 1           # a re-send follows
        else:
            waited = (time.perf_counter_ns() - t0) / 1e9
            raise LockstepTimeout(f"hil-sim: no command for cycle {k} (t = {t_k} ns) after "
                                  f"{self.retries + 1} sends over {waited:.3g} s (waits up to "
                                  f"{self.timeout_s:g} s each)")
        self.rtt_ns.append(time.perf_counter_ns() - t0)
        if attempt == 0:                  # a clean round trip: what the waits scale with
            self._recent.append(self.rtt_ns[-1])
        return {v: ActuatorCommand(t_k, u, k) for v, u in zip(self.controlled, us)}

    def record(self, vehicle) -> None:
        return None                     # the flight software's records are in its process

    def inject_load(self, vehicle, ns: int) -> None:
        if ns:
            raise ConfigError("faults: cpu_overload cannot be injected into another process")

    def stats(self) -> dict:
        rtt = np.asarray(self.rtt_ns, dtype=float) / 1e3
        return {"cycles": int(rtt.size), "retransmits": self.retransmits,
                "bad_frames": self.codec.bad_frames,
                "dropped": dict(sorted(self.codec.dropped.items())),
                "rtt_median_us": float(np.median(rtt)) if rtt.size else 0.0}

    def close(self, abort: str | None = None) -> None:
        """Tell the flight side the run is over: POWEROFF, or with ``abort`` the abort message
        with its reason (three times each: datagrams may be lost)."""
        for _ in range(3):
            self.transport.send(self.codec.abort(abort) if abort is not None
                                else self.codec.heartbeat(running=False))


def run_truth(scenario: Scenario, link, timeout_s: float = hil_policy.TIMEOUT_S,
              retries: int = hil_policy.RETRIES, handshake_s: float = 10.0,
              key: bytes | None = None, wire: str = "float64") -> HilRun:
    """The truth side: run the scenario through the cycle engine against the flight side
    behind the transport ``link`` (:class:`LoopbackLink` or :class:`UdpLink`); ``key`` signs
    every frame and accepts only signed ones.

    Raises
    ------
    HilAborted
        No heartbeat from the flight side within ``handshake_s``, no command for a frame after
        ``retries`` re-sends of ``timeout_s`` each, or an abort from the flight side. The flight
        side is sent the abort with its reason first; ``stats`` has the link's counts.
    """
    plan = check_hil_scenario(scenario, wire)
    vehicles = vehicles_of(plan)
    mav = MavlinkLink(link, plan.plant.m, timeout_s, retries, key, wire,
                      [v.name for v in plan.vehicles],
                      [v.name for v in plan.vehicles if v.controlled])
    faults = FaultPlan(scenario.cfg.faults, plan.measured_size)
    try:
        mav.handshake(handshake_s)
        loop = run_loop(vehicles, mav, plan.clock.period_ns, plan.clock.cycles, faults, None)
    except LockstepTimeout as exc:
        mav.close(abort=str(exc).removeprefix("hil-sim: "))
        raise HilAborted(str(exc), mav.stats()) from None
    except BaseException as exc:
        record = ending_of(exc)               # an interrupt says so to the flight side
        mav.close(abort=record["reason"] if record["status"] == "aborted"
                  else f"interrupted ({record['reason']})")
        raise
    mav.close()
    if plan.formation is not None:
        return _formation_run(loop, vehicles, plan, mav)
    truth = vehicles[0].truth
    track = loop.tracks[None]
    costs = cost_terms_of(truth, plan.weights.S_f)
    return HilRun(t_ns=np.asarray(track.t_ns[:-1], dtype=np.int64), x=np.asarray(track.x[:-1]),
                  u=np.asarray(track.u), state_cost=costs.state, control_cost=costs.control,
                  terminal_cost=costs.terminal, outcome=truth.outcome(),
                  x_final=np.asarray(truth.terminal_state()), wall_s=loop.wall_s,
                  rtt_ns=np.asarray(mav.rtt_ns, dtype=np.int64),
                  retransmits=mav.retransmits, bad_frames=mav.codec.bad_frames,
                  outcome_kind=truth.OUTCOME, truth_path=truth.path)


def _formation_run(loop, vehicles, plan: RunPlan, mav: MavlinkLink) -> HilRun:
    """A formation's HIL run, as :func:`sim.engine.formation_run.run_consensus` reports it:
    ``u`` (K, N, m) the followers' commands, ``x_final`` (N + 1, n) every truth's final state
    (the leader first), the costs summed over the followers and ``by_vehicle`` each one's
    outcome (docking errors, J and its parts)."""
    from sim.engine.formation_run import consensus_outcomes

    by_vehicle, (terms, _, xs) = consensus_outcomes(loop, vehicles, plan)
    followers = [v.name for v in vehicles if v.actuator is not None]
    return HilRun(t_ns=np.asarray(loop.tracks[vehicles[0].name].t_ns[:-1], dtype=np.int64),
                  x=xs[:-1], u=np.stack([np.asarray(loop.tracks[n].u) for n in followers],
                                        axis=1),
                  state_cost=sum(t["state"] for t in terms),
                  control_cost=sum(t["control"] for t in terms),
                  terminal_cost=sum(t["terminal"] for t in terms), outcome={},
                  x_final=xs[-1], wall_s=loop.wall_s,
                  rtt_ns=np.asarray(mav.rtt_ns, dtype=np.int64), retransmits=mav.retransmits,
                  bad_frames=mav.codec.bad_frames, outcome_kind="docking",
                  truth_path=vehicles[0].truth.path, by_vehicle=by_vehicle)


def _handshake(link, codec: HilCodec, handshake_s: float) -> None:
    deadline = time.monotonic() + handshake_s
    while time.monotonic() < deadline:
        link.send(codec.heartbeat())
        reply = link.recv(0.1)
        messages = codec.parse(reply) if reply else []
        reason = abort_reason(messages)
        if reason is not None:
            raise LockstepTimeout(f"hil-sim: the flight side aborted: {reason}")
        if any(m.get_type() == "HEARTBEAT" for m in messages):
            return
    raise LockstepTimeout(f"hil-sim: no heartbeat from the flight side within {handshake_s:g} s")


def _await_command(link, codec: HilCodec, t_usec: int, m: int, vehicles: int, timeout_s: float):
    """The commands (one per commanded vehicle, ``vehicles`` of them) answering time
    ``t_usec`` (older answers are skipped), or None on timeout.

    Raises
    ------
    LockstepTimeout
        The flight side sent its abort message.
    """
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        reply = link.recv(left)
        if reply is None:
            return None
        messages = codec.parse(reply)
        reason = abort_reason(messages)
        if reason is not None:
            raise LockstepTimeout(f"hil-sim: the flight side aborted: {reason}")
        commands = codec.decode_commands(messages, t_usec, m)
        if commands is not None and len(commands) == vehicles:
            return commands
    return None


def loopback_flight(scenario: Scenario, gains_path: str | os.PathLike[str],
                    key: bytes | None = None, wire: str = "float64") -> FlightServer:
    """A flight server in this process, booted from ``gains_path``, reading ``wire``."""
    plan = check_hil_scenario(scenario, wire)
    segment = build_flight(plan, load_matching(gains_path, plan.table_basis.design))
    return FlightServer(segment, plan.measured_size, key=key,
                        needs_schedule=scenario.plant.schedule[0] != "t", wire=wire)


def serve_flight(scenario: Scenario, gains_path: str | os.PathLike[str], host: str = "127.0.0.1",
                 port: int = 0, idle_timeout_s: float = 10.0, ready=None,
                 log_path: str | os.PathLike[str] | None = None, flush_every: int = 100,
                 key: bytes | None = None, peer: tuple[str, int] | None = None,
                 wire: str = "float64") -> dict:
    """The flight process: answer frames on ``(host, port)`` until the truth powers off.

    ``ready(port)`` is called once the socket is bound (``port = 0`` picks a free one). With
    ``log_path`` the flight process logs every cycle it ran (sensor frame, command, terms,
    timing, events; no truth: it has none) with the run metadata and the gain table, so that
    ``thetad verify`` replays it. Only one peer drives it: ``peer`` (host, port) when given,
    else the first address whose datagram the link accepts (a heartbeat of the truth's system
    id, signed with ``key`` when there is one); datagrams from any other address are dropped
    and counted (``dropped.foreign_address``).

    Raises
    ------
    HilAborted
        No datagram for ``idle_timeout_s`` (the truth disappeared), or the truth's abort
        message; ``stats`` has the counts.
    """
    server = loopback_flight(scenario, gains_path, key, wire)
    try:
        peer_addr = None if peer is None else (socket.gethostbyname(peer[0]), int(peer[1]))
    except OSError as exc:
        raise ConfigError(f"--peer {peer[0]}:{peer[1]}: {exc.strerror or exc}") from None
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((host, int(port)))
    except OSError as exc:
        sock.close()
        raise ConfigError(f"--listen {host}:{port}: {exc.strerror or exc}") from None
    log = None
    if log_path is not None:
        from config.assembly import run_metadata
        from config.scenario import epoch_ns
        from telemetry.cycle_rows import VehicleNames
        from telemetry.log_writer import InlineLog, LogSpec

        plant = scenario.plant
        budget_ns = server.executive.fsw.budget.budget_ns
        names = tuple(VehicleNames(v, (), plant.measured_names(), tuple(plant.control_names),
                                   "none", budget_ns)
                      for v in server.segment.observed)
        # in this thread: the flight process shares the machine with the truth's process
        try:
            log = InlineLog(LogSpec(str(log_path),
                                    run_metadata(scenario, server.executive.fsw.table),
                                    flush_every, epoch_ns(scenario.cfg.log_epoch),
                                    (("gains.npz", str(gains_path)),), names))
        except BaseException:
            sock.close()
            raise
        server.log = log
    failure: str | None = None
    record = None                            # how the run ended, for the flight log
    try:
        if ready is not None:
            ready(sock.getsockname()[1])
        sock.settimeout(idle_timeout_s)
        with frozen_heap():             # no full collection walks the boot's heap mid-step
            while not server.finished:
                try:
                    datagram, sender = sock.recvfrom(65536)
                except socket.timeout:
                    failure = (f"hil-fsw: no frame from the truth within {idle_timeout_s:g} s "
                               f"after {server.counts['cycles']} cycles")
                    break
                if peer_addr is not None and sender != peer_addr:
                    server.drop("foreign_address")
                    continue
                handshakes = server.counts["heartbeats"]
                reply = server.handle(datagram)
                if peer_addr is None and server.counts["heartbeats"] > handshakes:
                    peer_addr = sender                # the first accepted heartbeat's sender drives
                if reply:
                    sock.sendto(reply, sender)
        failure = failure or (f"hil-fsw: {server.aborted}" if server.aborted else None)
        reason = "" if failure is None else failure.removeprefix("hil-fsw: ")
        record = (ending("completed") if failure is None else
                  ending("interrupted" if "aborted: interrupted (SIG" in reason else "aborted",
                         reason))
    except BaseException as exc:
        record = ending_of(exc)
        raise
    finally:
        sock.close()
        if log is not None:
            for v in server.segment.controlled:
                for cycle, t_ns, kind, detail in server.segment.executives[v].events():
                    log.event(v, cycle, t_ns, kind, detail)
            log_info = log.close(record)
    stats = server.stats()
    if log is not None:
        stats["log"] = log_info
    if failure is not None:
        stats["aborted"] = failure.removeprefix("hil-fsw: ")
        raise HilAborted(failure, stats)
    return stats


def run_two_process(scenario: Scenario, scenario_arg: str, gains_path: Path,
                    overrides: Sequence[str],
                    timeout_s: float = hil_policy.TIMEOUT_S, retries: int = hil_policy.RETRIES,
                    startup_s: float = 60.0,
                    flight_log: Path | None = None, key_file: Path | None = None,
                    relay=None, wire: str = "float64") -> HilRun:
    """The demo: start ``thetad hil-fsw`` as a child process, run the truth here against it over
    UDP on loopback, and collect the flight side's statistics. The child is killed if anything
    fails. With ``key_file`` both sides sign every frame (``--mavlink-key``). ``relay(port)``,
    when given, puts something between the two (a :class:`sim.engine.udp_relay.LossyRelay`
    for tests and benchmarks): it gets the flight port and returns the object the truth
    connects to (its ``port``; ``close()`` is called at the end)."""
    check_hil_scenario(scenario, wire)
    key = None if key_file is None else load_key(key_file)
    cmd = [sys.executable, "-m", "sim.app.main", "hil-fsw", scenario_arg, "--gains",
           str(gains_path), "--listen", "127.0.0.1:0", "--json", "--wire", wire]
    if key_file is not None:
        cmd += ["--mavlink-key", str(key_file)]
    for item in overrides:
        cmd += ["--set", item]
    if flight_log is not None:
        cmd += ["--out", str(flight_log)]
    # its own session: a Ctrl-C in the terminal reaches the truth's process alone, which tells
    # the flight process (an abort saying "interrupted") and so ends both with one line
    child = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             start_new_session=True)
    link = between = None
    told = False                         # whether the flight process was told to stop
    try:
        port = _read_port(child, startup_s)
        if relay is not None:
            between = relay(port)
            port = between.port
        link = UdpLink("127.0.0.1", port)
        told = True                      # run_truth ends with POWEROFF or an abort, always
        run = run_truth(scenario, link, timeout_s, retries, handshake_s=startup_s, key=key,
                        wire=wire)
        try:
            out, err = child.communicate(timeout=max(10.0, 5 * timeout_s))
        except subprocess.TimeoutExpired:
            raise HilAborted("hil: the flight process did not exit after the run") from None
        if child.returncode != 0:
            raise HilAborted(f"hil: the flight process exited with {child.returncode}: "
                             f"{err.strip().splitlines()[-1] if err.strip() else ''}")
        import json

        run.flight = json.loads(out.strip().splitlines()[-1])
        return run
    finally:
        if link is not None:
            link.close()
        if between is not None:
            between.close()
        if child.poll() is None:
            try:                         # told to stop (POWEROFF, an abort): it closes its log
                child.wait(timeout=5 if told else 0.01)
            except BaseException:        # not in time, or a second Ctrl-C: ended now
                child.kill()
                child.wait(timeout=10)


def _read_port(child: subprocess.Popen, startup_s: float) -> int:
    """The port the flight process printed (``listening on HOST:PORT``) on its first line."""
    import selectors

    with selectors.DefaultSelector() as sel:
        sel.register(child.stdout, selectors.EVENT_READ)
        if not sel.select(timeout=startup_s):
            raise HilAborted(f"hil-fsw did not start within {startup_s:g} s")
    line = child.stdout.readline()
    if not line.startswith("listening on "):
        err = child.stderr.read() if child.poll() is not None else ""
        raise HilAborted(f"hil-fsw did not start: {line.strip()} {err.strip()}".strip())
    return int(line.rsplit(":", 1)[1])


def compare_in_process(run: HilRun, reference) -> dict:
    """How far a HIL run is from the in-process run (``reference``: a RunResult, or a
    formation's ConsensusResult: its costs summed over the followers, its final states every
    truth's)."""
    k = min(run.u.shape[0], reference.u.shape[0])
    du = np.abs(run.u[:k] - reference.u[:k])
    scale = np.maximum(np.abs(reference.u[:k]), 1e-300)
    cost = float(np.sum(reference.cost))
    x_final = getattr(reference, "x_final", None)
    x_final = reference.x[-1] if x_final is None else x_final
    return {"cycles": int(reference.u.shape[0]), "cost": cost,
            "cost_rel_diff": abs(run.cost - cost) / max(abs(cost), 1e-300),
            "u_max_abs_diff": float(du.max()) if du.size else 0.0,
            "u_max_rel_diff": float((du / scale).max()) if du.size else 0.0,
            "final_state_max_abs_diff": float(np.max(np.abs(run.x_final - x_final)))}

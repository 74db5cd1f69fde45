"""The HIL flight process (``thetad hil-fsw``, or ``python -m config.flight_process``): the
flight software built from the run's plan and booted from its gain table, behind the MAVLink
link (:mod:`telemetry.mavlink_hil`), and nothing of the simulator: this program imports
``fsw``, ``config`` and ``telemetry`` only (tests/test_layers.py checks every import at any
depth; tests/test_hil.py runs it and finds no ``sim`` module loaded), so it is the program one
would put on a flight computer.

:class:`FlightServer` is the flight side without its socket (one datagram in, at most one
out), so that the same exchange runs in-process (the truth side's loopback,
:class:`sim.engine.hil.LoopbackLink`) and over UDP (:func:`serve_flight`). The flight side
boots its flight software from the gain-table file, answers every new frame with one command,
answers a repeated frame with the command it already computed (it never steps twice for one
frame), ignores frames older than the last, and stops on the truth's POWEROFF heartbeat or
after ``idle_timeout_s`` without a frame.
"""

from __future__ import annotations

import os
import socket
from collections import Counter
import numpy as np

from config.assembly import build_flight
from config.plan import RunPlan, plan_of
from config.scenario import Scenario
from fsw.errors import ConfigError
from fsw.executive.segment import FlightSegment
from fsw.gains.match import load_matching
from fsw.interfaces import SensorFrame
from fsw.runtime.heap import frozen_heap
from telemetry.cycle_rows import flight_row, observed_row
from telemetry.mavlink_hil import (FSW_SYSTEM_ID, HilCodec, abort_reason, is_heartbeat,
                                   is_poweroff, pacing_of, wire_limits, wire_of)
from telemetry.mavlink_stream import LinkLost
from telemetry.run_end import ending, ending_of


class FlightAborted(RuntimeError):
    """The flight process ended without the truth's POWEROFF (no frame for its idle timeout, or
    an abort); ``stats`` has its counts so far."""

    def __init__(self, reason: str, stats: dict | None = None) -> None:
        super().__init__(reason)
        self.stats = stats or {}


#: vehicles one datagram carries (a signed THETAD_STATE is 176 bytes; a UDP datagram on a
#: 1500-byte Ethernet path holds 1472)
MAX_VEHICLES = 8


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
                 wire: str = "float64", realtime: bool = False) -> None:
        self.segment = segment
        #: realtime (the truth does not wait): a frame further ahead than the next cycle's is
        #: stepped on, the cycles between counted as skipped; a frame with a newer one queued
        #: behind it is not stepped on (superseded)
        self.realtime = realtime
        #: the first commanded vehicle's executive (a one-vehicle run's own)
        self.executive = executive = segment.executives[segment.controlled[0]]
        self.n = n_measured
        #: the flight recorder (:class:`telemetry.log_writer.InlineLog`), or None
        self.log = log
        self.codec = HilCodec(FSW_SYSTEM_ID, key=key, wire=wire, realtime=realtime)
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

    def handle(self, datagram: bytes, newest: bool = True) -> bytes | None:
        """Process one datagram from the truth; return the reply to send (or None).
        ``newest`` False (realtime): a newer frame is queued behind it, so its frame is not
        stepped on. :meth:`parse` then :meth:`act`."""
        return self.act(self.parse(datagram), newest)

    def parse(self, datagram: bytes) -> list:
        """The well-formed messages of the truth in ``datagram`` (what is dropped is counted,
        and logged as a ``link`` event)."""
        before = Counter(self.codec.dropped)
        messages = self.codec.parse(datagram)
        if self.log is not None and self.codec.dropped != before:
            grown = sorted((self.codec.dropped - before).items())
            self.log.event(None, self.counts["cycles"], max(self._last_t_usec, 0) * 1000, "link",
                           "dropped: " + ", ".join(f"{k} {v}" for k, v in grown))
        return messages

    @staticmethod
    def carries_frames(messages: list) -> bool:
        """Whether parsed ``messages`` hold a frame (a state message of either wire)."""
        return any(m.get_type() in ("THETAD_STATE", "ODOMETRY") for m in messages)

    def act(self, messages: list, newest: bool = True) -> bytes | None:
        """:meth:`handle` on messages already parsed."""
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
            pacing, mine = pacing_of(heartbeat), "realtime" if self.realtime else "lockstep"
            if pacing != mine:               # ... and run at the same pacing
                self.finished = True
                self.aborted = (f"the truth runs {pacing}, this flight process {mine} "
                                f"(--pacing)")
                return self.codec.abort(f"pacing: truth {pacing}, flight {mine}")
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
        if not newest:
            self.drop("superseded", state.t_usec)   # realtime: a newer frame is waiting
            return None
        expected = 0 if self._last_t_usec < 0 else self._last_t_usec + self.period_usec
        ahead = state.t_usec - expected
        if ahead and not (self.realtime and ahead > 0 and ahead % self.period_usec == 0):
            self.drop("unexpected_time", state.t_usec)
            return None
        if ahead:                                   # realtime: the truth went on without us
            self.counts["skipped_cycles"] += ahead // self.period_usec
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
                "stale_frames": self.counts["stale_frames"],
                **({"skipped_cycles": self.counts["skipped_cycles"]} if self.realtime else {}),
                "bad_frames": self.codec.bad_frames,
                "unexpected_messages": self.codec.unexpected,
                "dropped": dict(sorted(self.codec.dropped.items())),
                "aborted": self.aborted, **timing}


def check_link_scenario(scenario: Scenario, wire: str = "float64") -> RunPlan:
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



def flight_server(scenario: Scenario, gains_path: str | os.PathLike[str],
                  key: bytes | None = None, wire: str = "float64",
                  realtime: bool = False, slow_ns: int = 0) -> FlightServer:
    """A flight server in this process, booted from ``gains_path``, reading ``wire``;
    ``slow_ns``: busy time added inside every control step (a slowed flight computer, for a
    realtime run's deadlines)."""
    plan = check_link_scenario(scenario, wire)
    segment = build_flight(plan, load_matching(gains_path, plan.table_basis.design))
    for executive in segment.executives.values():     # a deliberately slowed flight computer
        executive.fsw.injected_load_ns = int(slow_ns)
    return FlightServer(segment, plan.measured_size, key=key,
                        needs_schedule=scenario.plant.schedule[0] != "t", wire=wire,
                        realtime=realtime)


class _UdpPort:
    """The flight process's UDP socket: one peer drives it (``peer``, else the first address
    whose heartbeat the link accepts); datagrams from others are dropped and counted."""

    def __init__(self, host: str, port: int, peer: tuple[str, int] | None,
                 realtime: bool) -> None:
        try:
            self.peer = None if peer is None else (socket.gethostbyname(peer[0]), int(peer[1]))
        except OSError as exc:
            raise ConfigError(f"--peer {peer[0]}:{peer[1]}: {exc.strerror or exc}") from None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, int(port)))
        except OSError as exc:
            self.sock.close()
            raise ConfigError(f"--listen {host}:{port}: {exc.strerror or exc}") from None
        self.realtime = realtime
        self.port = self.sock.getsockname()[1]

    def receive(self, timeout_s: float) -> list[tuple[bytes, tuple]] | None:
        """The datagrams waiting (in realtime every one queued; else one), None on timeout."""
        self.sock.settimeout(timeout_s)
        try:
            first = self.sock.recvfrom(65536)
        except socket.timeout:
            return None
        return [first] + (_queued(self.sock) if self.realtime else [])

    def accepts(self, sender, server: "FlightServer") -> bool:
        if self.peer is not None and sender != self.peer:
            server.drop("foreign_address")
            return False
        return True

    def answered(self, sender, opened: bool) -> None:
        """The first accepted heartbeat's sender drives from now on."""
        if self.peer is None and opened:
            self.peer = sender

    def send(self, reply: bytes, sender) -> None:
        self.sock.sendto(reply, sender)

    def close(self) -> None:
        self.sock.close()


class _SerialPort:
    """The flight process's serial line (:class:`telemetry.mavlink_stream.SerialTransport`):
    one peer by construction."""

    def __init__(self, path: str, baud: int, wire: str) -> None:
        from telemetry.mavlink_hil import dialect_of
        from telemetry.mavlink_stream import SerialTransport

        try:
            self.transport = SerialTransport(path, baud, dialect_of(wire))
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        self.port = self.transport.name

    def receive(self, timeout_s: float) -> list[tuple[bytes, None]] | None:
        chunk = self.transport.recv(timeout_s)
        return None if chunk is None else [(chunk, None)]

    def accepts(self, sender, server: "FlightServer") -> bool:
        return True

    def answered(self, sender, opened: bool) -> None:
        pass

    def send(self, reply: bytes, sender) -> None:
        self.transport.send(reply)

    def close(self) -> None:
        self.transport.close()


def serve_flight(scenario: Scenario, gains_path: str | os.PathLike[str], host: str = "127.0.0.1",
                 port: int = 0, idle_timeout_s: float = 10.0, ready=None,
                 log_path: str | os.PathLike[str] | None = None, flush_every: int = 100,
                 key: bytes | None = None, peer: tuple[str, int] | None = None,
                 wire: str = "float64", realtime: bool = False, slow_ns: int = 0,
                 serial: tuple[str, int] | None = None) -> dict:
    """The flight process: answer frames on ``(host, port)`` (or on the serial line
    ``serial`` = (path, baud)) until the truth powers off.

    ``ready(port)`` is called once the socket is bound (``port = 0`` picks a free one; a serial
    line: its name). With ``log_path`` the flight process logs every cycle it ran (sensor
    frame, command, terms, timing, events; no truth: it has none) with the run metadata and the
    gain table, so that ``thetad verify`` replays it. Only one peer drives it: ``peer`` (host,
    port) when given, else the first address whose datagram the link accepts (a heartbeat of
    the truth's system id, signed with ``key`` when there is one); datagrams from any other
    address are dropped and counted (``dropped.foreign_address``).

    Raises
    ------
    FlightAborted
        No datagram for ``idle_timeout_s`` (the truth disappeared), or the truth's abort
        message; ``stats`` has the counts.
    """
    server = flight_server(scenario, gains_path, key, wire, realtime, slow_ns)
    link = (_SerialPort(*serial, wire) if serial is not None
            else _UdpPort(host, port, peer, realtime))
    try:
        log = _flight_log(scenario, server, gains_path, log_path, flush_every)
    except BaseException:
        link.close()
        raise
    failure: str | None = None
    record = None                            # how the run ended, for the flight log
    try:
        if ready is not None:
            ready(link.port)
        with frozen_heap():             # no full collection walks the boot's heap mid-step
            while not server.finished:
                queued = link.receive(idle_timeout_s)
                if queued is None:
                    failure = (f"hil-fsw: no frame from the truth within {idle_timeout_s:g} s "
                               f"after {server.counts['cycles']} cycles")
                    break
                parsed = [(server.parse(datagram), sender) for datagram, sender in queued
                          if link.accepts(sender, server)]
                # realtime: only the last datagram that carries a frame is stepped on
                last = max((i for i, (m, _) in enumerate(parsed) if server.carries_frames(m)),
                           default=-1)
                for i, (messages, sender) in enumerate(parsed):
                    handshakes = server.counts["heartbeats"]
                    reply = server.act(messages, newest=i >= last)
                    link.answered(sender, server.counts["heartbeats"] > handshakes)
                    if reply:
                        link.send(reply, sender)
        failure = failure or (f"hil-fsw: {server.aborted}" if server.aborted else None)
        reason = "" if failure is None else failure.removeprefix("hil-fsw: ")
        record = (ending("completed") if failure is None else
                  ending("interrupted" if "aborted: interrupted (SIG" in reason else "aborted",
                         reason))
    except LinkLost as exc:                     # the serial line failed under the run
        failure = f"hil-fsw: {exc}"
        record = ending("aborted", str(exc))
    except BaseException as exc:
        record = ending_of(exc)
        raise
    finally:
        link.close()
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
        raise FlightAborted(failure, stats)
    return stats


def _flight_log(scenario: Scenario, server: FlightServer, gains_path, log_path, flush_every):
    """The flight recorder (:class:`telemetry.log_writer.InlineLog`) of ``server``, or None:
    every vehicle's frames and every commanded one's commands, the run metadata and the gain
    table."""
    if log_path is None:
        return None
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
    log = InlineLog(LogSpec(str(log_path), run_metadata(scenario, server.executive.fsw.table),
                            flush_every, epoch_ns(scenario.cfg.log_epoch),
                            (("gains.npz", str(gains_path)),), names))
    server.log = log
    return log


def _queued(sock: socket.socket) -> list[tuple[bytes, tuple]]:
    """Every datagram already waiting on ``sock`` (none blocks)."""
    out, timeout = [], sock.gettimeout()
    sock.setblocking(False)
    try:
        while True:
            try:
                out.append(sock.recvfrom(65536))
            except (BlockingIOError, InterruptedError):
                return out
    finally:
        sock.settimeout(timeout)                # the idle timeout again

"""The two-process HIL-style mode: truth and flight software in separate processes, MAVLink over UDP
(this module is the truth's side and the demo; the flight process is :mod:`config.flight_process`,
a program of its own).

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

import socket
import subprocess
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from config.flight_process import (FlightAborted, FlightServer, check_link_scenario,
                                   flight_server, serve_flight)
from config.plan import RunPlan
from config.scenario import Scenario
from fsw.errors import ConfigError
from fsw.interfaces import ActuatorCommand
from sim.engine import hil_policy
from sim.engine.costs import cost_terms_of
from sim.engine.links import LockstepTimeout
from sim.engine.loop import run_loop
from sim.engine.pacing import Pacer
from sim.engine.vehicles import vehicles_of
from sim.environment.faults import FaultPlan
from telemetry.run_end import ending_of
from telemetry.mavlink_hil import SIM_SYSTEM_ID, HilCodec, abort_reason, load_key
from telemetry.mavlink_stream import LinkLost

#: the flight side of the link, as the truth's tests and the demo start it: the flight process
#: (:mod:`config.flight_process`) in this process, and its checks of what the link carries
loopback_flight = flight_server
check_hil_scenario = check_link_scenario
__all__ = ["FlightAborted", "FlightServer", "HilAborted", "HilRun", "LoopbackLink", "MavlinkLink",
           "UdpLink", "check_hil_scenario", "compare_in_process", "loopback_flight",
           "run_truth", "run_two_process", "serve_flight"]


class HilAborted(LockstepTimeout):
    """A HIL run was aborted (by this side or the other); ``stats`` has the counts so far."""

    def __init__(self, reason: str, stats: dict | None = None) -> None:
        super().__init__(reason)
        self.stats = stats or {}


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


def serial_link(serial: tuple[str, int], wire: str = "float64"):
    """The truth's transport on the serial line ``serial`` = (path, baud)
    (:class:`telemetry.mavlink_stream.SerialTransport`, framing the ``wire``'s dialect)."""
    from telemetry.mavlink_hil import dialect_of
    from telemetry.mavlink_stream import SerialTransport

    try:
        return SerialTransport(*serial, dialect_of(wire))
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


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
    #: how the truth was paced: ``pacing`` ("lockstep" or "realtime"), and in realtime the
    #: deadline's ``deadline_us``, ``deadline_misses``, ``first_misses`` and the loop's start
    #: lateness (``late_cycles``, ``jitter_p99_us``, ``lateness_max_us``)
    pacing: dict = field(default_factory=dict)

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
                "rtt_p90_us": float(np.percentile(rtt, 90)) if rtt.size else 0.0,
                "retransmits": self.retransmits, "bad_frames": self.bad_frames,
                **self.pacing}


class MavlinkLink:
    """The engine's link to a flight side behind a datagram transport (:class:`LoopbackLink`
    or :class:`UdpLink`): each cycle's frame goes out (THETAD_STATE, or ODOMETRY on the float32 wire), the answering
    HIL_ACTUATOR_CONTROLS comes back; a missing answer is re-requested by re-sending the frame
    (re-encoded, so a signed frame gets a fresh signature) ``retries`` times, ``timeout_s``
    each, then the run is aborted. An abort from the flight side aborts the run at once."""

    def __init__(self, transport, m: int, timeout_s: float = hil_policy.TIMEOUT_S,
                 retries: int = hil_policy.RETRIES, key: bytes | None = None,
                 wire: str = "float64", observed: Sequence = (None,),
                 controlled: Sequence = (None,), deadline_s: float | None = None) -> None:
        self.transport = transport
        self.m = m
        #: realtime: each command's deadline after its frame is sent, s (None: lockstep)
        self.deadline_s = deadline_s
        self.misses: list[int] = []            # the cycles whose command came too late
        self._held: dict | None = None         # the commands the truth flies on a miss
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
        if self.deadline_s is not None:
            return self._exchange_realtime(sent, t_k, k)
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

    def _exchange_realtime(self, sent, t_k: int, k: int) -> dict:
        """Send the frame once and wait for its commands until the deadline; a miss flies the
        last commands received (zero before the first) and is counted (the late answer is
        skipped when it comes: it answers an older time)."""
        t0 = time.perf_counter_ns()
        self.transport.send(self.codec.states(t_k, k, sent))
        sent_ns = time.perf_counter_ns()
        us = _await_command(self.transport, self.codec, t_k // 1000, self.m,
                            len(self.controlled), self.deadline_s)
        if us is not None and time.perf_counter_ns() - sent_ns > self.deadline_s * 1e9:
            us = None                  # in, but after the deadline (a socket waits ≥ 1 ms)
        if us is None:
            self.misses.append(k)
            if self._held is None:
                zero = np.zeros(self.m)
                return {v: ActuatorCommand(t_k, zero.copy(), k) for v in self.controlled}
            return {v: ActuatorCommand(t_k, c.u, k) for v, c in self._held.items()}
        self.rtt_ns.append(time.perf_counter_ns() - t0)
        self._held = {v: ActuatorCommand(t_k, u, k) for v, u in zip(self.controlled, us)}
        return dict(self._held)

    def record(self, vehicle) -> None:
        return None                     # the flight software's records are in its process

    def inject_load(self, vehicle, ns: int) -> None:
        if ns:
            raise ConfigError("faults: cpu_overload cannot be injected into another process")

    def stats(self) -> dict:
        rtt = np.asarray(self.rtt_ns, dtype=float) / 1e3
        out = {"cycles": int(rtt.size), "retransmits": self.retransmits,
               "bad_frames": self.codec.bad_frames,
               "dropped": dict(sorted(self.codec.dropped.items())),
               "rtt_median_us": float(np.median(rtt)) if rtt.size else 0.0}
        if self.deadline_s is not None:
            out.update(deadline_us=self.deadline_s * 1e6, deadline_misses=len(self.misses),
                       first_misses=self.misses[:20])
        return out

    def close(self, abort: str | None = None) -> None:
        """Tell the flight side the run is over: POWEROFF, or with ``abort`` the abort message
        with its reason (three times each: datagrams may be lost; a line already lost takes
        none)."""
        from telemetry.mavlink_stream import LinkLost

        for _ in range(3):
            try:
                self.transport.send(self.codec.abort(abort) if abort is not None
                                    else self.codec.heartbeat(running=False))
            except LinkLost:
                return


def run_truth(scenario: Scenario, link, timeout_s: float = hil_policy.TIMEOUT_S,
              retries: int = hil_policy.RETRIES, handshake_s: float = 10.0,
              key: bytes | None = None, wire: str = "float64",
              pacing: str = "lockstep") -> HilRun:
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
    if pacing not in ("lockstep", "realtime"):
        raise ConfigError(f"--pacing {pacing!r}: a HIL run is paced \"lockstep\" (the truth "
                          f"waits for each command) or \"realtime\" (it does not)")
    plan = check_hil_scenario(scenario, wire)
    vehicles = vehicles_of(plan)
    clock, cfg = plan.clock, plan.cfg
    pacer = deadline_s = None
    if pacing == "realtime":                   # the truth on the wall clock: it does not wait
        pacer = Pacer("realtime", clock.period_ns, float(cfg.accel), float(cfg.late_fraction),
                      clock.cycles)
        deadline_s = hil_policy.DEADLINE_FRACTION * pacer.wall_period_ns / 1e9
    mav = MavlinkLink(link, plan.plant.m, timeout_s, retries, key, wire,
                      [v.name for v in plan.vehicles],
                      [v.name for v in plan.vehicles if v.controlled], deadline_s)
    mav.codec.realtime = pacing == "realtime"          # said in its heartbeats
    faults = FaultPlan(scenario.cfg.faults, plan.measured_size)
    try:
        mav.handshake(handshake_s)
        loop = run_loop(vehicles, mav, clock.period_ns, clock.cycles, faults, pacer)
    except LockstepTimeout as exc:
        mav.close(abort=str(exc).removeprefix("hil-sim: "))
        raise HilAborted(str(exc), mav.stats()) from None
    except LinkLost as exc:                     # the serial line failed under the run
        mav.close(abort="the link was lost")
        raise HilAborted(f"hil-sim: {exc}", mav.stats()) from None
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
                  outcome_kind=truth.OUTCOME, truth_path=truth.path,
                  pacing=_pacing_of(loop, mav))


def _pacing_of(loop, mav: MavlinkLink) -> dict:
    """:attr:`HilRun.pacing` of a run."""
    if mav.deadline_s is None:
        return {"pacing": "lockstep"}
    link = mav.stats()
    return {"pacing": "realtime", **{k: link[k] for k in ("deadline_us", "deadline_misses",
                                                         "first_misses")},
            **loop.pacing_stats}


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
                  truth_path=vehicles[0].truth.path, by_vehicle=by_vehicle,
                  pacing=_pacing_of(loop, mav))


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


def run_two_process(scenario: Scenario, scenario_arg: str, gains_path: Path,
                    overrides: Sequence[str],
                    timeout_s: float = hil_policy.TIMEOUT_S, retries: int = hil_policy.RETRIES,
                    startup_s: float = 60.0,
                    flight_log: Path | None = None, key_file: Path | None = None,
                    relay=None, wire: str = "float64", pacing: str = "lockstep",
                    flight_args: Sequence[str] = ()) -> HilRun:
    """The demo: start ``thetad hil-fsw`` as a child process, run the truth here against it over
    UDP on loopback, and collect the flight side's statistics. The child is killed if anything
    fails. With ``key_file`` both sides sign every frame (``--mavlink-key``). ``relay(port)``,
    when given, puts something between the two (a :class:`sim.engine.udp_relay.LossyRelay`
    for tests and benchmarks): it gets the flight port and returns the object the truth
    connects to (its ``port``; ``close()`` is called at the end). ``pacing`` "realtime": both
    sides on the wall clock (the truth does not wait); ``flight_args``: more options of the
    flight process (``--slow-us``, ``--cpu``)."""
    check_hil_scenario(scenario, wire)
    key = None if key_file is None else load_key(key_file)
    cmd = [sys.executable, "-m", "config.flight_cli", scenario_arg, "--gains",
           str(gains_path), "--listen", "127.0.0.1:0", "--json", "--wire", wire,
           "--pacing", pacing, *flight_args]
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
                        wire=wire, pacing=pacing)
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

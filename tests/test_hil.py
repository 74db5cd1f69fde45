"""The two-process HIL mode: MAVLink over UDP on loopback, lockstep, timeouts, float32 framing."""

from __future__ import annotations

import numpy as np
import pytest

from fsw.gains import table as gain_table
from sim.app.main import EXIT_BAD_INPUT, EXIT_RUN_ABORTED, main
from sim.engine.run import design_for, run_scenario
from sim.engine.hil import (FlightServer, LoopbackLink, UdpLink, compare_in_process, loopback_flight,
                     run_truth, run_two_process)
from sim.engine.links import LockstepTimeout
from config.scenario import load_scenario
from fsw.errors import ConfigError
from telemetry.mavlink_hil import SIM_SYSTEM_ID, HilCodec, abort_reason

SHORT = ["tf = 0.3"]


@pytest.fixture
def short_run(tmp_path):
    scenario = load_scenario("benchmark2d", {"tf": 0.3})
    gains = tmp_path / "g.npz"
    gain_table.save(design_for(scenario), gains)
    return scenario, gains


def test_on_the_float64_wire_the_loopback_run_is_the_in_process_run_bit_for_bit(short_run):
    scenario, gains = short_run
    run = run_truth(scenario, LoopbackLink(loopback_flight(scenario, gains)))
    ref = run_scenario(scenario, gains, design=False)
    diff = compare_in_process(run, ref)
    assert np.array_equal(run.u, ref.u) and run.cost == ref.cost
    assert np.array_equal(run.x_final, ref.x_final)
    assert all(diff[k] == 0 for k in ("cost_rel_diff", "u_max_abs_diff", "u_max_rel_diff",
                                      "final_state_max_abs_diff")), diff


def test_loopback_run_is_the_in_process_run_within_float32(short_run):
    scenario, gains = short_run
    run = run_truth(scenario, LoopbackLink(loopback_flight(scenario, gains, wire="float32")),
                    wire="float32")
    ref = run_scenario(scenario, gains, design=False)
    diff = compare_in_process(run, ref)
    assert run.u.shape == ref.u.shape == (300, 2)
    assert np.array_equal(run.u, run.u.astype(np.float32).astype(float))   # framed as float32
    assert diff["u_max_abs_diff"] <= 2.0 ** -22 * np.abs(ref.u).max()       # a few float32 ulps
    assert diff["cost_rel_diff"] < 1e-6
    assert diff["u_max_abs_diff"] > 0                                       # not the float64 run


@pytest.mark.slow
def test_two_processes_over_udp_give_the_loopback_bits(short_run):
    scenario, gains = short_run
    reference = run_truth(scenario, LoopbackLink(loopback_flight(scenario, gains)))
    log = gains.parent / "flight.mcap"
    run = run_two_process(scenario, "benchmark2d", gains, SHORT, timeout_s=2.0, flight_log=log)
    assert np.array_equal(run.u, reference.u) and run.cost == reference.cost
    stats = run.link_stats()
    assert stats["cycles"] == 300 and stats["cycles_per_s"] > 0 and stats["rtt_median_us"] > 0
    assert run.flight["cycles"] == 300 and run.flight["bad_frames"] == 0
    # the flight process's own log replays bit for bit, and holds the frames it saw
    assert main(["verify", str(log)]) == 0
    assert main(["replay", str(log), "--rrd", str(gains.parent / "flight.rrd")]) == 0
    from replay.log_reader import read_log

    frames = sorted(read_log(log).messages["/fsw/sensor"], key=lambda m: m["cycle"])
    assert len(frames) == 300
    x = np.array([list(f["x"].values()) for f in frames])
    assert np.array_equal(x, run.x)                # the float64 wire: the frames as measured


def test_repeated_stale_and_corrupted_frames_have_defined_answers(short_run):
    scenario, gains = short_run
    server = loopback_flight(scenario, gains)
    codec = HilCodec(SIM_SYSTEM_ID)
    first = codec.state(0, 0, np.array([10.0, 10.0]), True, None)
    second = codec.state(1_000_000, 1, np.array([9.9, 9.9]), True, None)
    truth = HilCodec(SIM_SYSTEM_ID)
    assert server.handle(codec.heartbeat()) is not None      # the session opens

    def answer(datagram):
        (msg,) = truth.parse(datagram)
        return msg.time_usec, list(msg.controls)

    reply = server.handle(first)
    assert answer(server.handle(first)) == answer(reply)   # the same answer, not a second step
    assert answer(server.handle(second)) != answer(reply)
    assert server.handle(first) is None                    # older than the last: ignored
    bad = bytearray(second)
    bad[-3] ^= 0xFF                                         # payload byte: the CRC fails
    assert server.handle(bytes(bad)) is None
    other = codec._mav.statustext_encode(2, b"not a frame").pack(codec._mav)
    assert answer(server.handle(bytes(other) + second)) == answer(server.handle(second))
    s = server.stats()
    assert (s["cycles"], s["repeated_frames"], s["stale_frames"]) == (2, 3, 1)
    assert s["bad_frames"] == 1 and s["unexpected_messages"] == 1
    assert len(server.executive.records) == 2


class _DiesAfter(LoopbackLink):
    """A flight side that stops answering after ``n`` commands (a peer that disappears)."""

    def __init__(self, server: FlightServer, n: int) -> None:
        super().__init__(server)
        self.n = n
        self.sent: list[bytes] = []

    def send(self, datagram: bytes) -> None:
        self.sent.append(datagram)
        if self.server.counts["cycles"] < self.n:
            super().send(datagram)


def test_a_flight_side_that_disappears_aborts_the_run_cleanly(short_run):
    scenario, gains = short_run
    link = _DiesAfter(loopback_flight(scenario, gains), 5)
    with pytest.raises(LockstepTimeout, match="no command for cycle 5") as info:
        run_truth(scenario, link, timeout_s=0.05, retries=2)
    assert info.value.stats["retransmits"] == 2 and info.value.stats["cycles"] == 5   # re-sends
    codec = HilCodec(2)
    last = codec.parse(link.sent[-1])                      # the abort, with its reason, sent
    assert abort_reason(last).startswith("no command for cycle 5")


def test_no_flight_process_at_all_is_a_handshake_timeout(short_run):
    import socket

    scenario, _ = short_run
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    link = UdpLink("127.0.0.1", port)
    try:
        with pytest.raises(LockstepTimeout, match="no heartbeat"):
            run_truth(scenario, link, handshake_s=0.3)
    finally:
        link.close()


def test_hil_fsw_without_a_truth_exits_aborted(short_run, capsys):
    _, gains = short_run
    rc = main(["hil-fsw", "benchmark2d", "--gains", str(gains), "--listen", "127.0.0.1:0",
               "--idle-timeout", "0.2", "--set", "tf = 0.3"])
    assert rc == EXIT_RUN_ABORTED
    assert "no frame from the truth within 0.2 s" in capsys.readouterr().err


def test_hil_refuses_plants_that_do_not_fit_odometry(capsys):
    assert main(["hil", "j2formation", "--wire", "float32"]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "12 measured values do not fit one ODOMETRY message (at most 9 on the float32" in err
    assert "--wire float64 carries up to 16" in err
    assert main(["hil-sim", "benchmark2d", "--connect", "nowhere"]) == EXIT_BAD_INPUT
    assert "--connect 'nowhere': expected HOST:PORT" in capsys.readouterr().err


def test_the_flight_side_runs_its_estimator_over_the_link(tmp_path):
    """The θ-D filter runs in the flight software behind the link as it does in process (its
    table the gain table's, an estimate every cycle), and the run is the in-process run's to
    the float32 framing's rounding."""
    scenario = load_scenario("benchmark2d", {"tf": 0.3, "estimator": "thetad",
                                             "sensor": {"noise_std": [0.05, 0.05], "seed": 2}})
    gains = tmp_path / "g.npz"
    gain_table.save(design_for(scenario), gains)
    flight = loopback_flight(scenario, gains)
    run = run_truth(scenario, LoopbackLink(flight))
    ref = run_scenario(scenario, gains, design=False)
    diff = compare_in_process(run, ref)
    assert run.u.shape == ref.u.shape == (300, 2)
    fsw = flight.executive.fsw
    assert fsw.estimator.name == "thetad" and fsw.estimator.table_source == "gain table"
    assert len(fsw.estimates) == 300
    assert diff["cost_rel_diff"] < 1e-5
    assert diff["u_max_abs_diff"] <= 1e-5 * np.abs(ref.u).max()


@pytest.mark.parametrize("truth_wire, flight_wire", [("float32", "float64"),
                                                     ("float64", "float32")])
def test_the_two_sides_must_read_the_same_wire(short_run, truth_wire, flight_wire):
    """Each HEARTBEAT says its sender's wire; a flight process of another wire aborts the run at
    the handshake, naming both, before a frame is stepped on."""
    from sim.engine.hil import HilAborted

    scenario, gains = short_run
    server = loopback_flight(scenario, gains, wire=flight_wire)
    with pytest.raises(HilAborted, match=f"aborted: wire: truth {truth_wire}, flight "
                                         f"{flight_wire}"):
        run_truth(scenario, LoopbackLink(server), handshake_s=1.0, wire=truth_wire)
    assert not server.executive.records
    assert server.aborted == (f"the truth sends the {truth_wire} wire, this flight process "
                              f"reads {flight_wire} (--wire)")


def test_a_formation_flies_over_the_link_bit_for_bit(tmp_path):
    """One flight process serves the formation: every observed vehicle's frame in one datagram,
    every follower's command back; the run is the in-process consensus run to the bit, and the
    float32 wire (one vehicle a message set) refuses it by name."""
    from sim.engine.formation_run import run_consensus

    scenario = load_scenario("consensus", {"tf": 2.0})
    gains = tmp_path / "g.npz"
    gain_table.save(design_for(scenario), gains)
    server = loopback_flight(scenario, gains)
    run = run_truth(scenario, LoopbackLink(server))
    ref = run_consensus(scenario, gains, design=False, outputs={})
    assert run.u.shape == ref.u.shape and run.u.shape[1] == len(ref.names) > 1
    assert np.array_equal(run.u, ref.u) and np.array_equal(run.x_final, ref.x[-1])
    assert run.cost == float(np.sum(ref.cost))
    assert [run.by_vehicle[n]["cost"] for n in ref.names] == ref.cost
    assert server.stats()["cycles"] == ref.u.shape[0]
    with pytest.raises(ConfigError, match="the float32 wire carries one vehicle"):
        loopback_flight(scenario, gains, wire="float32")


@pytest.mark.slow
def test_a_formation_over_udp_gives_the_loopback_bits_and_its_flight_log_verifies(tmp_path):
    scenario = load_scenario("consensus", {"tf": 1.0})
    gains = tmp_path / "g.npz"
    gain_table.save(design_for(scenario), gains)
    reference = run_truth(scenario, LoopbackLink(loopback_flight(scenario, gains)))
    log = tmp_path / "flight.mcap"
    run = run_two_process(scenario, "consensus", gains, ["tf = 1.0"], flight_log=log)
    assert np.array_equal(run.u, reference.u) and run.cost == reference.cost
    assert run.flight["cycles"] == reference.u.shape[0] and run.flight["bad_frames"] == 0
    assert main(["verify", str(log)]) == 0


_FLIGHT_ALONE = """
import sys
import numpy as np
from config.flight_process import flight_server
from config.scenario import load_scenario
from telemetry.mavlink_hil import SIM_SYSTEM_ID, HilCodec

server = flight_server(load_scenario("benchmark2d", {"tf": 0.3}), sys.argv[1])
truth = HilCodec(SIM_SYSTEM_ID)
server.handle(truth.heartbeat())
reply = server.handle(truth.state(0, 0, np.array([1.0, -1.0]), True, None))
assert reply and server.stats()["cycles"] == 1
print(sorted(m for m in sys.modules if m == "sim" or m.startswith("sim.")))
"""


def test_the_flight_process_is_a_program_of_its_own(short_run):
    """Booting from the gain table and stepping on a frame, the flight process loads no module
    of the simulator (the layer test checks its imports; this runs them, lazy ones too); on
    its own (``python -m config.flight_cli``, the thetad-fsw script) a bad input is one line,
    exit 2."""
    import subprocess
    import sys

    _, gains = short_run
    out = subprocess.run([sys.executable, "-c", _FLIGHT_ALONE, str(gains)], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
    bad = subprocess.run([sys.executable, "-m", "config.flight_cli", "benchmark2d", "--gains",
                          str(gains), "--listen", "nowhere"], capture_output=True, text=True,
                         timeout=120)
    assert bad.returncode == EXIT_BAD_INPUT
    assert bad.stderr.strip().splitlines() == [
        "thetad-fsw: error: --listen 'nowhere': expected HOST:PORT (port 0-65535)"]
    no_cpu = subprocess.run([sys.executable, "-m", "config.flight_cli", "benchmark2d", "--gains",
                             str(gains), "--cpu", "4096"], capture_output=True, text=True,
                            timeout=120)
    assert no_cpu.returncode == EXIT_BAD_INPUT and "--cpu 4096: not one of" in no_cpu.stderr


@pytest.mark.slow
def test_in_realtime_the_truth_does_not_wait_and_a_slow_flight_computer_misses_deadlines(
        tmp_path):
    """``--pacing realtime``: the truth runs on the wall clock; a command later than its
    deadline (half the period) is a miss, counted, and the plant flies the last command; a
    flight process slowed past the deadline misses (nearly) every cycle and the run still ends
    with its outcome. Lockstep is untouched (the other tests)."""
    scenario = load_scenario("benchmark2d", {"tf": 0.5})
    gains = tmp_path / "g.npz"
    gain_table.save(design_for(scenario), gains)
    slowed = run_two_process(scenario, "benchmark2d", gains, ["tf = 0.5"], pacing="realtime",
                             flight_args=["--slow-us", "2000"])
    stats = slowed.link_stats()
    assert stats["pacing"] == "realtime" and stats["deadline_us"] == 500.0
    assert stats["deadline_misses"] >= 0.9 * slowed.u.shape[0] and slowed.u.shape[0] == 500
    assert np.isfinite(slowed.cost) and np.all(np.isfinite(slowed.x_final))   # it ended
    assert {"late_cycles", "jitter_p99_us", "lateness_max_us"} <= set(stats)
    held = slowed.u[1:][np.all(slowed.u[1:] == slowed.u[:-1], axis=1)]
    assert held.shape[0] >= 0.5 * slowed.u.shape[0]        # the last command, flown again


class _NullModem:
    """Two pseudo-terminal pairs joined master to master by a thread: their two slave paths
    are the two ends of one serial cable."""

    def __init__(self) -> None:
        import os
        import threading

        self.fds = [os.openpty() for _ in range(2)]
        self.paths = [os.ttyname(slave) for _, slave in self.fds]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._copy, daemon=True)
        self._thread.start()

    def _copy(self) -> None:
        import os
        import select

        (m0, _), (m1, _) = self.fds
        other = {m0: m1, m1: m0}
        while not self._stop.is_set():
            ready, _, _ = select.select([m0, m1], [], [], 0.05)
            for fd in ready:
                try:
                    os.write(other[fd], os.read(fd, 65536))
                except OSError:
                    return

    def close(self) -> None:
        import os

        self._stop.set()
        self._thread.join(timeout=2)
        for master, slave in self.fds:
            os.close(master)
            os.close(slave)


def test_over_a_serial_line_the_run_is_the_udp_runs_bit_for_bit(tmp_path):
    """``--link serial:PATH:BAUD`` on both sides, over a pseudo-terminal pair: the RLV at 50 Hz
    gives the loopback (UDP-equivalent) run's bits."""
    import threading

    from config.flight_process import serve_flight
    from sim.engine.hil import serial_link

    scenario = load_scenario("rlv", {"t_max": 2.0})
    gains = tmp_path / "g.npz"
    gain_table.save(design_for(scenario), gains)
    reference = run_truth(scenario, LoopbackLink(loopback_flight(scenario, gains)))
    cable = _NullModem()
    out = {}
    flight = threading.Thread(target=lambda: out.update(stats=serve_flight(
        scenario, gains, idle_timeout_s=10.0, serial=(cable.paths[1], 115200))), daemon=True)
    flight.start()
    link = serial_link((cable.paths[0], 115200))
    try:
        run = run_truth(scenario, link, handshake_s=10.0)
    finally:
        link.close()
        flight.join(timeout=10)
        cable.close()
    assert np.array_equal(run.u, reference.u) and run.cost == reference.cost
    assert run.u.shape[0] == reference.u.shape[0] > 50
    assert out["stats"]["cycles"] == run.u.shape[0] and out["stats"]["bad_frames"] == 0


def test_the_two_sides_must_run_at_the_same_pacing(short_run):
    """A realtime truth against a lockstep flight process (or the other way) is refused at the
    handshake, naming both, as a wire mismatch is."""
    from sim.engine.hil import HilAborted

    scenario, gains = short_run
    server = loopback_flight(scenario, gains, realtime=True)
    with pytest.raises(HilAborted, match="aborted: pacing: truth lockstep, flight realtime"):
        run_truth(scenario, LoopbackLink(server), handshake_s=1.0)
    assert not server.executive.records


def test_the_flight_processs_counts_read_as_words():
    """Without --json the flight process says what it did in lines, not a Python dict."""
    from config.flight_cli import format_stats

    text = format_stats({"cycles": 12, "repeated_frames": 1, "stale_frames": 0, "bad_frames": 2,
                         "unexpected_messages": 0, "dropped": {"superseded": 3},
                         "aborted": "the truth aborted: x", "step_median_us": 15.0,
                         "step_p99_us": 30.0, "step_max_us": 90.0,
                         "log": {"path": "f.mcap"}})
    assert text.splitlines()[0] == "hil-fsw: 12 cycles stepped, aborted: the truth aborted: x"
    assert "dropped: superseded 3" in text and "flight log: f.mcap" in text
    assert "{" not in text

"""The HIL link in a hostile world (docs/reliability.md): stray and random datagrams, spoofed
senders, far-future frames, signing, and aborts that both sides see. Loopback only, bounded."""

from __future__ import annotations

import socket
import threading

import numpy as np
import pytest

from config.scenario import load_scenario
from fsw.gains import table as gain_table
from sim.engine.hil import (FlightAborted, HilAborted, LoopbackLink, MavlinkLink, UdpLink,
                            loopback_flight, run_truth, serve_flight)
from sim.engine.run import design_for
from telemetry.mavlink_hil import SIM_SYSTEM_ID, HilCodec

KEY = bytes(range(32))


@pytest.fixture(scope="module")
def rlv(tmp_path_factory):
    """A short RLV run: its plant needs the schedule value (downrange) in every frame set."""
    scenario = load_scenario("rlv", {"t_max": 1.0})
    gains = tmp_path_factory.mktemp("rlv") / "g.npz"
    gain_table.save(design_for(scenario), gains)
    reference = run_truth(scenario, LoopbackLink(loopback_flight(scenario, gains)))
    return scenario, gains, reference


class _Noisy(LoopbackLink):
    """Delivers ``noise(i)`` datagrams to the flight side before every real one."""

    def __init__(self, server, noise) -> None:
        super().__init__(server)
        self.noise, self.i = noise, 0

    def send(self, datagram: bytes) -> None:
        for stray in self.noise(self.i):
            self.server.handle(stray)
        self.i += 1
        super().send(datagram)


def _same(run, reference):
    assert np.array_equal(run.u, reference.u) and run.cost == reference.cost
    assert run.outcome == reference.outcome


def test_a_datagram_ending_in_a_frame_start_does_not_swallow_the_next_frame(rlv):
    scenario, gains, reference = rlv
    server = loopback_flight(scenario, gains)
    link = _Noisy(server, lambda i: [b"junk\xfd\xff"])
    _same(run_truth(scenario, link), reference)
    assert server.stats()["dropped"]["partial_frame"] == link.i       # one per datagram sent


def test_a_thousand_random_datagrams_change_nothing(rlv):
    scenario, gains, reference = rlv
    rng = np.random.default_rng(16)
    cycles = reference.u.shape[0]
    per_cycle = -(-1000 // cycles)
    server = loopback_flight(scenario, gains)
    noise = lambda i: [rng.integers(0, 256, rng.integers(1, 300)).astype(np.uint8).tobytes()
                       for _ in range(per_cycle)]
    _same(run_truth(scenario, _Noisy(server, noise)), reference)
    assert server.stats()["cycles"] == cycles


def _opened(server, codec):
    """``server`` after the truth's handshake heartbeat (what opens its session)."""
    assert server.handle(codec.heartbeat()) is not None
    return server


def test_a_frame_set_without_its_schedule_value_is_never_stepped_on(rlv):
    scenario, gains, _ = rlv
    codec = HilCodec(SIM_SYSTEM_ID)
    server = _opened(loopback_flight(scenario, gains), codec)
    assert server.handle(codec.state(0, 0, np.ones(4), True, None)) is None
    assert server.stats()["dropped"] == {"incomplete_frame_set": 1}
    assert not server.executive.records


def test_far_future_and_skipped_frames_are_refused_not_stepped_on(rlv):
    scenario, gains, _ = rlv
    codec = HilCodec(SIM_SYSTEM_ID)
    server = _opened(loopback_flight(scenario, gains), codec)
    x = np.array([300.0, -0.5, 10000.0, 0.17])
    assert server.handle(codec.state(10**15, 0, x, True, 0.0)) is None      # t = 1e12 µs
    assert server.handle(codec.state(0, 0, x, True, 0.0)) is not None      # the real cycle 0
    assert server.handle(codec.state(40_000_000, 2, x, True, 6.0)) is None  # skips cycle 1
    assert server.handle(codec.state(20_000_000, 1, x, True, 6.0)) is not None
    s = server.stats()
    assert s["cycles"] == 2 and s["dropped"] == {"unexpected_time": 2}


def test_signed_links_run_as_unsigned_ones_and_refuse_unsigned_frames(rlv):
    scenario, gains, reference = rlv
    server = loopback_flight(scenario, gains, key=KEY)
    _same(run_truth(scenario, LoopbackLink(server), key=KEY), reference)
    unsigned = HilCodec(SIM_SYSTEM_ID)
    x = np.array([300.0, -0.5, 10000.0, 0.17])
    fresh = loopback_flight(scenario, gains, key=KEY)
    assert fresh.handle(unsigned.heartbeat()) is None
    assert fresh.handle(unsigned.state(0, 0, x, True, 0.0)) is None
    # every unsigned frame is a bad one: the heartbeat and the state's THETAD_STATE
    assert fresh.stats()["dropped"]["bad_frame"] == 2 and not fresh.executive.records
    wrong = HilCodec(SIM_SYSTEM_ID, key=bytes(32))
    assert fresh.handle(wrong.state(0, 0, x, True, 0.0)) is None
    with pytest.raises(HilAborted, match="no heartbeat"):       # an unsigned truth gets nowhere
        run_truth(scenario, LoopbackLink(loopback_flight(scenario, gains, key=KEY)),
                  handshake_s=0.2)


def _flight_thread(scenario, gains, **kwargs):
    """serve_flight on a free loopback port, in a thread; returns (port, result holder)."""
    ready, out = threading.Event(), {}

    def serve():
        try:
            out["stats"] = serve_flight(scenario, gains, port=0, idle_timeout_s=5.0,
                                        ready=lambda p: (out.update(port=p), ready.set()),
                                        **kwargs)
        except FlightAborted as exc:                 # the flight process's own end
            out["aborted"], out["stats"] = str(exc), exc.stats
    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    assert ready.wait(10)
    return out["port"], out, thread


def test_a_spoofed_poweroff_and_a_far_future_frame_from_another_socket_are_ignored(rlv,
                                                                                     tmp_path):
    from replay.log_reader import read_log

    scenario, gains, reference = rlv
    flight_log = tmp_path / "flight.mcap"
    port, out, thread = _flight_thread(scenario, gains, log_path=flight_log)
    spoofer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    forged = HilCodec(SIM_SYSTEM_ID)                  # even the truth's own system id
    x = np.array([300.0, -0.5, 10000.0, 0.17])

    class Spoofed(UdpLink):
        sends = 0

        def send(self, datagram):
            Spoofed.sends += 1
            if Spoofed.sends == 10:
                spoofer.sendto(forged.heartbeat(running=False), ("127.0.0.1", port))
                spoofer.sendto(forged.state(10**15, 0, x, True, 0.0), ("127.0.0.1", port))
            super().send(datagram)

    link = Spoofed("127.0.0.1", port)
    try:
        run = run_truth(scenario, link, handshake_s=5.0)
    finally:
        link.close()
        spoofer.close()
    thread.join(10)
    _same(run, reference)
    assert "aborted" not in out and out["stats"]["dropped"]["foreign_address"] == 2
    assert out["stats"]["cycles"] == reference.u.shape[0]
    events = [m for m in read_log(flight_log).messages["/fsw/events"] if m["kind"] == "link"]
    assert [e["detail"] for e in events] == ["dropped: foreign_address"] * 2   # in the log


def test_a_truth_abort_ends_the_flight_process_as_an_abort(rlv, tmp_path):
    """The flight process exits as aborted, and its flight log is whole and says ``aborted``
    with the truth's reason (it used to read complete)."""
    from replay.log_reader import read_log

    scenario, gains, _ = rlv
    flight_log = tmp_path / "flight.mcap"
    port, out, thread = _flight_thread(scenario, gains, log_path=flight_log)
    link = UdpLink("127.0.0.1", port)
    mav = MavlinkLink(link, scenario.plant.m)
    try:
        mav.handshake(5.0)
        mav.close(abort="stopped by the operator")
    finally:
        link.close()
    thread.join(10)
    assert out["aborted"] == "hil-fsw: the truth aborted: stopped by the operator"
    assert out["stats"]["aborted"] == "the truth aborted: stopped by the operator"
    log = read_log(flight_log)
    assert log.ending["status"] == "aborted" and not log.complete
    assert log.ending["reason"] == "the truth aborted: stopped by the operator"


def test_five_percent_loss_duplicates_and_reorders_give_the_loss_free_outcome(rlv):
    """A real UDP relay between the two sides: 5 % loss, 5 % duplicates, 5 % reorders each way,
    with the default timeouts and retries; the outcome is the loss-free one bit for bit."""
    from sim.engine.udp_relay import LossyRelay

    scenario, gains, reference = rlv
    port, out, thread = _flight_thread(scenario, gains)
    relay = LossyRelay(port, loss=0.05, duplicate=0.05, reorder=0.05, seed=5)
    link = UdpLink("127.0.0.1", relay.port)
    try:
        run = run_truth(scenario, link, handshake_s=5.0)
    finally:
        link.close()
        thread.join(10)
        relay.close()
    _same(run, reference)
    assert relay.stats.dropped > 0 and relay.stats.duplicated > 0 and relay.stats.reordered > 0
    assert run.retransmits > 0 and "aborted" not in out
    assert out["stats"]["repeated_frames"] > 0            # answered again, never stepped twice


def test_a_replayed_signed_frame_is_refused_even_after_a_partial_one(rlv):
    scenario, gains, _ = rlv
    truth = HilCodec(SIM_SYSTEM_ID, key=KEY)
    server = _opened(loopback_flight(scenario, gains, key=KEY), truth)
    x = np.array([300.0, -0.5, 10000.0, 0.17])
    first = truth.state(0, 0, x, True, 0.0)
    assert server.handle(first) is not None
    server.handle(b"junk\xfd\xff")                      # a partial frame in between
    bad = server.stats()["bad_frames"]
    assert server.handle(first) is None                 # the same signed bytes again: refused
    stats = server.stats()
    assert stats["cycles"] == 1 and stats["dropped"]["replayed_or_duplicate"] == 1
    assert stats["bad_frames"] == bad                   # a duplicate is not a bad frame


@pytest.fixture(scope="module")
def benchmark(tmp_path_factory):
    scenario = load_scenario("benchmark2d", {"tf": 0.5, "dt": 0.01})
    gains = tmp_path_factory.mktemp("b2d") / "g.npz"
    gain_table.save(design_for(scenario), gains)
    reference = run_truth(scenario, LoopbackLink(loopback_flight(scenario, gains)))
    return scenario, gains, reference


def test_a_frame_before_the_handshake_changes_nothing(benchmark):
    """One datagram from any local socket before the truth's heartbeat (the issue's
    ``HilCodec(1).state(0, 0, [5, 5], …)``): dropped, never stepped on, the run's bits the
    same."""
    scenario, gains, reference = benchmark
    server = loopback_flight(scenario, gains)
    stray = HilCodec(SIM_SYSTEM_ID)
    assert server.handle(stray.state(0, 0, np.array([5.0, 5.0]), True, None)) is None
    assert not server.executive.records
    _same(run_truth(scenario, LoopbackLink(server)), reference)
    assert server.stats()["dropped"] == {"before_handshake": 1}


@pytest.mark.parametrize("forged", ["poweroff", "abort"])
def test_a_poweroff_or_abort_before_the_handshake_is_ignored(benchmark, forged):
    scenario, gains, reference = benchmark
    server = loopback_flight(scenario, gains)
    stray = HilCodec(SIM_SYSTEM_ID)
    datagram = stray.heartbeat(running=False) if forged == "poweroff" else stray.abort("forged")
    assert server.handle(datagram) is None and not server.finished and not server.aborted
    _same(run_truth(scenario, LoopbackLink(server)), reference)
    assert server.stats()["cycles"] == reference.u.shape[0]


def test_a_signed_session_replayed_into_a_later_flight_process_is_refused(benchmark,
                                                                          monkeypatch):
    """Frames captured from an earlier signed session (its heartbeat and its first frame) sent
    to a flight process that came up later: refused as ``before_session``, never stepped on,
    not counted as bad frames; the real session then runs bit for bit."""
    import telemetry.mavlink_hil as mavlink_hil

    scenario, gains, reference = benchmark
    earlier = HilCodec(SIM_SYSTEM_ID, key=KEY)
    captured = [earlier.heartbeat(), earlier.state(0, 0, np.array([5.0, 5.0]), True, None)]
    now = mavlink_hil.signing_now()
    later = now + int(3 * mavlink_hil.CLOCK_SKEW_S * 1e5)      # booted 3 skews later
    monkeypatch.setattr(mavlink_hil, "signing_now", lambda: later)
    server = loopback_flight(scenario, gains, key=KEY)
    for datagram in captured:
        assert server.handle(datagram) is None
    assert not server.session_open and not server.executive.records
    stats = server.stats()
    assert stats["dropped"] == {"before_session": 2} and stats["bad_frames"] == 0
    _same(run_truth(scenario, LoopbackLink(server), key=KEY), reference)

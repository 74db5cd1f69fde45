"""MAVLink 2 command framing into a .tlog: every command present, float32 rounding, CRC."""

import struct

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from sim.engine.run import run_scenario
from config.scenario import load_scenario
from telemetry.mavlink_commands import LOCKSTEP_FLAG


def _records(path):
    """(timestamp µs, frame bytes) of a tlog written by us (each frame's length from its header)."""
    data = path.read_bytes()
    out, i = [], 0
    while i < len(data):
        ts = struct.unpack(">Q", data[i:i + 8])[0]
        assert data[i + 8] == 0xFD                          # MAVLink 2 magic
        length = 10 + data[i + 9] + 2                       # header + payload + CRC (unsigned)
        out.append((ts, data[i + 8:i + 8 + length]))
        i += 8 + length
    return out


def _run(tmp_path, **overrides):
    scenario = load_scenario("benchmark2d", {"tf": 1.5, **overrides})
    return run_scenario(scenario, tmp_path / "g.npz", mavlink_tlog=tmp_path / "cmd.tlog")


def test_every_command_is_framed_and_decodes(tmp_path):
    res = _run(tmp_path)
    conn = mavutil.mavlink_connection(str(tmp_path / "cmd.tlog"))
    controls, heartbeats, seqs = [], 0, []
    while (msg := conn.recv_match()) is not None:
        seqs.append(msg.get_seq())
        if msg.get_type() == "HIL_ACTUATOR_CONTROLS":
            controls.append(msg.controls[:2])
            assert msg.flags & LOCKSTEP_FLAG == 0
        elif msg.get_type() == "HEARTBEAT":
            heartbeats += 1
    assert len(controls) == res.u.shape[0] and heartbeats == 2          # t = 0 s and 1 s
    assert seqs == [i % 256 for i in range(len(seqs))]
    framed = np.array(controls)
    assert np.array_equal(framed, res.u.astype(np.float32).astype(float))   # float32, exactly
    rel = np.abs(framed - res.u) / np.maximum(np.abs(res.u), 1e-300)
    assert rel.max() <= 2.0 ** -24


def test_lockstep_runs_set_the_lockstep_flag(tmp_path):
    _run(tmp_path, pacing="lockstep", tf=0.05)
    conn = mavutil.mavlink_connection(str(tmp_path / "cmd.tlog"))
    flags = [m.flags for m in iter(conn.recv_match, None) if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
    assert flags and all(f & LOCKSTEP_FLAG for f in flags)


def test_a_corrupted_frame_is_rejected_by_crc_and_counted(tmp_path):
    _run(tmp_path, tf=0.01)
    records = _records(tmp_path / "cmd.tlog")
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    bad = bytearray(records[1][1])
    bad[15] ^= 0xFF                                         # flip a payload byte
    stream = bytes(records[0][1]) + bytes(bad) + b"".join(bytes(f) for _, f in records[2:])
    decoded = [m for m in parser.parse_buffer(stream) or [] if m.get_type() != "BAD_DATA"]
    assert len(decoded) == len(records) - 1
    assert parser.total_receive_errors >= 1


def test_commands_stream_to_a_udp_peer(tmp_path):
    import socket

    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(2.0)
    peer.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    port = peer.getsockname()[1]
    scenario = load_scenario("benchmark2d", {"tf": 0.2})
    res = run_scenario(scenario, tmp_path / "g.npz", mavlink=f"udp:127.0.0.1:{port}")
    parser = mavlink2.MAVLink(None)
    controls = []
    try:
        while len(controls) < res.u.shape[0]:
            for msg in parser.parse_buffer(peer.recv(4096)) or []:
                if msg.get_type() == "HIL_ACTUATOR_CONTROLS":
                    controls.append(msg.controls[:2])
    finally:
        peer.close()
    assert res.log["mavlink"] == {"target": f"udp:127.0.0.1:{port}",
                                  "frames": res.u.shape[0] + 1, "dropped": 0}   # + 1 heartbeat
    assert np.array_equal(np.array(controls), res.u.astype(np.float32).astype(float))


def test_a_udp_peer_that_is_not_there_costs_drops_not_a_stall(tmp_path):
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()                                           # nobody listens: ICMP port unreachable
    res = run_scenario(load_scenario("benchmark2d", {"tf": 0.2}), tmp_path / "g.npz",
                       mavlink=f"udp:127.0.0.1:{port}")
    m = res.log["mavlink"]
    assert m["frames"] + m["dropped"] == res.u.shape[0] + 1 and res.u.shape[0] == 200


def test_a_bad_mavlink_target_is_refused_naming_it():
    import pytest

    from telemetry.mavlink_commands import parse_output

    for bad in ("udp:localhost", "udp:host:99999", "serial:/dev/x", "tlog:"):
        with pytest.raises(ValueError, match="expected tlog:PATH or udp:HOST:PORT"):
            parse_output(bad)
    assert parse_output("udp:127.0.0.1:14550") == ("udp", ("127.0.0.1", 14550))

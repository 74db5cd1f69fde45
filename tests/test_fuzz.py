"""Fuzzing what thetad reads from outside (docs/reliability.md, "Trust"): gain-table files and
HIL datagrams, mutated byte by byte (hypothesis; the MCAP reader's byte fuzz is in
tests/test_log_trust.py). Every input ends in a defined refusal or a valid result: never another
exception, never a frame acted on that should not be."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from config.scenario import load_scenario
from fsw.errors import GainTableError
from fsw.gains import table as gain_table
from sim.engine.hil import loopback_flight
from sim.engine.run import design_for
from telemetry.mavlink_hil import SIM_SYSTEM_ID, HilCodec

FUZZ = settings(max_examples=150, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])


@pytest.fixture(scope="module")
def table_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("fuzz") / "g.npz"
    gain_table.save(design_for(load_scenario("benchmark2d", {"tf": 0.2, "dt": 0.01})), path)
    return path


def _mutated(data: bytes, edits) -> bytes:
    out = bytearray(data)
    for kind, where, payload in edits:
        pos = where % max(len(out), 1)
        if kind == "set":
            out[pos:pos + len(payload)] = payload
        elif kind == "insert":
            out[pos:pos] = payload
        elif kind == "delete":
            del out[pos:pos + len(payload) + 1]
        else:
            del out[pos:]
    return bytes(out)


EDITS = st.lists(st.tuples(st.sampled_from(["set", "insert", "delete", "cut"]),
                           st.integers(0, 10**7), st.binary(min_size=1, max_size=16)),
                 min_size=1, max_size=4)


@FUZZ
@given(edits=EDITS)
def test_a_mutated_gain_table_is_refused_or_is_the_same_table(table_file, tmp_path, edits):
    original = gain_table.load(table_file)
    path = tmp_path / "m.npz"
    path.write_bytes(_mutated(table_file.read_bytes(), edits))
    try:
        table = gain_table.load(path)
    except GainTableError:
        return
    assert table.content_hash == original.content_hash   # only a harmless byte moved (the zip's)


@pytest.fixture(scope="module")
def flight(table_file):
    return load_scenario("benchmark2d", {"tf": 0.2, "dt": 0.01}), table_file


@FUZZ
@given(edits=EDITS, handshake=st.booleans(), signed=st.booleans())
def test_mutated_hil_datagrams_never_raise_and_never_step_before_the_handshake(flight, edits,
                                                                               handshake, signed):
    scenario, gains = flight
    key = bytes(range(32)) if signed else None
    server = loopback_flight(scenario, gains, key=key)
    truth = HilCodec(SIM_SYSTEM_ID, key=key)
    if handshake:
        assert server.handle(truth.heartbeat()) is not None
    frame = truth.state(0, 0, np.array([1.0, -1.0]), True, None)
    reply = server.handle(_mutated(frame, edits))
    stats = server.stats()
    assert stats["cycles"] <= (1 if handshake else 0)
    if reply is not None:                       # answered: only a whole frame of an open session
        assert handshake and stats["cycles"] == 1 and len(server.executive.records) == 1
    if not handshake:
        assert not server.executive.records and not server.finished

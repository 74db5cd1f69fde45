"""thetad's HIL dialect (telemetry/dialect/thetad_hil.xml): the committed module is what
pymavlink's mavgen makes of the XML, its standard messages are the standard ones on the wire,
and its own carry float64 values exactly."""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common

from telemetry.dialect import generate, thetad_hil
from telemetry.mavlink_hil import FSW_SYSTEM_ID, SIM_SYSTEM_ID, HilCodec, wire_of


def test_the_committed_module_is_what_mavgen_makes_of_the_xml():
    committed = (generate.HERE / generate.MODULE).read_text()
    assert committed == generate.generated_text(), (
        "telemetry/dialect/thetad_hil.py differs from the XML: run "
        "'python telemetry/dialect/generate.py' and commit both")


def test_its_standard_messages_are_the_standards_on_the_wire():
    """HEARTBEAT and STATUSTEXT keep their ids and CRC extras: a standard parser reads them."""
    for name in ("heartbeat", "statustext"):
        ours = getattr(thetad_hil, f"MAVLink_{name}_message")
        theirs = getattr(common, f"MAVLink_{name}_message")
        assert (ours.id, ours.crc_extra) == (theirs.id, theirs.crc_extra)
    codec = HilCodec(SIM_SYSTEM_ID)
    standard = common.MAVLink(None)
    (beat,) = standard.parse_buffer(codec.heartbeat())
    assert beat.get_type() == "HEARTBEAT" and wire_of(beat) == "float64"


def test_a_frame_and_a_command_cross_at_full_precision():
    """Values no float32 holds (1 + 2⁻⁴⁰, 6945.123456789 km) cross unchanged, NaN schedule as
    none, several vehicles in one datagram."""
    truth, flight = HilCodec(SIM_SYSTEM_ID), HilCodec(FSW_SYSTEM_ID)
    x = np.array([1.0 + 2.0 ** -40, 6945.123456789, -1e-300, 3.0])
    y = np.array([7.0, -2.0 ** -30, 5.0, 1e300])
    states = flight.decode_states(flight.parse(truth.states(2_000_000, 2, [
        (x, True, None), (y, False, 123.456789012345)])), 4)
    assert [s.t_usec for s in states] == [2000, 2000] and [s.cycle for s in states] == [2, 2]
    assert np.array_equal(states[0].x, x) and np.array_equal(states[1].x, y)
    assert states[0].valid and not states[1].valid
    assert states[0].schedule is None and states[1].schedule == 123.456789012345
    u = [np.array([math.pi, -1e-17]), np.array([2.0 ** -50, 1.0])]
    got = truth.decode_commands(truth.parse(flight.commands(2000, u)), 2000, 2)
    assert all(np.array_equal(a, b) for a, b in zip(got, u))
    assert truth.decode_commands(truth.parse(flight.commands(1000, u)), 2000, 2) is None


def test_a_frame_for_another_plant_is_not_taken():
    truth, flight = HilCodec(SIM_SYSTEM_ID), HilCodec(FSW_SYSTEM_ID)
    (state,) = flight.decode_states(flight.parse(truth.state(0, 0, np.ones(3), True, None)), 4)
    assert not state.valid and np.isnan(state.x).all()

"""MCAP telemetry: every cycle is logged and reads back equal; metadata; strict JSON."""

import json
from collections import Counter

import numpy as np
import pytest
from mcap.reader import make_reader

from sim.app.main import main
from sim.engine.run import run_scenario
from config.scenario import load_scenario
from telemetry.jsonsafe import encode_message


def _read(path):
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        messages = [(ch.topic, sc.name, m.log_time, m.sequence, json.loads(m.data))
                    for sc, ch, m in reader.iter_messages(log_time_order=False)
                    if ch.message_encoding == "json"]
    return meta, messages


def test_every_cycle_reads_back_equal(tmp_path):
    scenario = load_scenario("benchmark2d", {"tf": 0.3, "sensor": {"noise_std": 0.01, "seed": 4}})
    res = run_scenario(scenario, tmp_path / "g.npz", log_path=tmp_path / "run.mcap", flush_every=7)
    meta, messages = _read(tmp_path / "run.mcap")
    counts = Counter(topic for topic, *_ in messages)
    cycles = res.u.shape[0]
    for topic in ("/truth/state", "/fsw/sensor", "/fsw/command", "/fsw/terms", "/fsw/timing",
                  "/sim/cost"):
        assert counts[topic] == cycles, topic
    assert counts["/sim/outcome"] == 1
    commands = sorted((b["cycle"], t, b) for topic, _, t, _, b in messages if topic == "/fsw/command")
    assert [cycle for cycle, _, _ in commands] == list(range(cycles))
    sequences = sorted(seq for topic, _, _, seq, _ in messages if topic == "/fsw/command")
    assert sequences == list(range(1, cycles + 1))          # the channel's message count
    from config.scenario import epoch_ns

    origin = epoch_ns(scenario.cfg.log_epoch)                          # log time = epoch + sim time
    assert [t - origin for _, t, _ in commands] == res.t_ns[:-1].tolist()
    assert [b["t_ns"] for _, _, b in commands] == res.t_ns[:-1].tolist()
    logged_u = np.array([[b["u"]["u1"], b["u"]["u2"]] for _, _, b in commands])
    assert np.array_equal(logged_u, res.u)                               # bit for bit
    truth = sorted((b["cycle"], b) for topic, _, _, _, b in messages if topic == "/truth/state")
    assert np.array_equal(np.array([[b["state"]["x1"], b["state"]["x2"]] for _, b in truth]),
                          res.truth_state[:-1])
    schemas = {topic: name for topic, name, *_ in messages}
    assert schemas["/fsw/command"] == "thetad.Command"
    run = meta["run"]
    assert run["gain_table_hash"] == res.table_hash and run["scenario"] == "benchmark2d"
    assert json.loads(run["config"])["tf"] == 0.3


def test_non_finite_values_are_null_with_a_flag():
    data = json.loads(encode_message({"u": {"a": float("nan"), "b": 1.0}, "v": [np.inf, np.float32(2)]}))
    assert data["u"]["a"] is None and data["v"][0] is None and data["v"][1] == 2.0
    assert data["_nonfinite"] == ["u.a", "v[0]"]


def test_a_rows_messages_skip_the_null_search_only_when_every_number_is_finite(tmp_path):
    """A row whose numbers are all finite is encoded without the search for null, to the
    same bytes; a NaN or an infinity in any of its fields (or a sum that overflows) sends
    its messages through the full check, which flags the non-finite value."""
    from telemetry import cycle_rows
    from telemetry.jsonsafe import encode_finite
    from telemetry.log_writer import InlineLog, LogSpec

    fields = dict(truth=[1.0, 2.0], x=[0.5, -0.5], schedule=3.0, u=[0.1], u_applied=[0.1],
                  contributions=[[0.05], [0.05]], norms=[0.05, 0.01], state_cost=1.0,
                  control_cost=2.0)
    assert cycle_rows._all_finite(**fields)
    for name, value in fields.items():
        for bad in (float("nan"), float("inf"), -float("inf")):
            if isinstance(value, list):
                broken = ([[bad]] + value[1:] if name == "contributions"
                          else [bad] + value[1:])
            else:
                broken = bad
            assert not cycle_rows._all_finite(**{**fields, name: broken}), (name, bad)
    assert not cycle_rows._all_finite(**{**fields, "x": [1.7e308, 1.7e308]})   # overflow
    assert cycle_rows._all_finite(**{**fields, "truth": None, "u": None, "u_applied": None,
                                     "schedule": None, "state_cost": None,
                                     "control_cost": None})
    message = {"cycle": 3, "t_ns": 30, "x": {"x1": 0.1, "x2": -2.5e-300}, "u": [1.0, 2.0]}
    assert encode_finite(message) == encode_message(message)

    names = cycle_rows.VehicleNames(None, ("x1", "x2"), ("x1", "x2"), ("u1",), "plant", 0)
    log = InlineLog(LogSpec(str(tmp_path / "r.mcap"), {}, 10, 0, (), (names,)))
    row = (None, 0, 0, [1.0, 2.0], True, [0.5, -0.5], None, [0.1], [0.1], 0, 2, 2, "none",
           [[0.05], [0.05]], [0.05, 0.01], 1000, "none", 1.0, 2.0)
    log.row(row)
    log.row((None, 1, 10, [1.0, 2.0], False, [float("nan"), -0.5], *row[6:]))
    log.close()
    sensed = [b for topic, _, _, _, b in _read(tmp_path / "r.mcap")[1] if topic == "/fsw/sensor"]
    assert sensed[0]["x"] == {"x1": 0.5, "x2": -0.5} and "_nonfinite" not in sensed[0]
    assert sensed[1]["x"]["x1"] is None and sensed[1]["_nonfinite"] == ["x.x1"]
    # names that are not plain strings (a user plant's numbers, numpy's strings) take the full
    # path, which writes them as text
    for i, given in enumerate([(1, 2), tuple(np.array(["x1", "x2"]))]):
        other = names._replace(measurement_names=given)
        log = InlineLog(LogSpec(str(tmp_path / f"n{i}.mcap"), {}, 10, 0, (), (other,)))
        log.row(row)
        log.close()
        sensed = [b for topic, _, _, _, b in _read(tmp_path / f"n{i}.mcap")[1]
                  if topic == "/fsw/sensor"]
        assert sensed == [{"cycle": 0, "t_ns": 0, "valid": True,
                           "x": {str(given[0]): 0.5, str(given[1]): -0.5}}]


def test_an_unwritable_output_path_is_refused_before_the_run(capsys, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code = main(["run", "benchmark2d", "--set", "tf=0.1", "--out", str(blocker / "run.mcap"),
                 "--out-dir", str(tmp_path)])
    assert code == 2 and "--out" in capsys.readouterr().err


def test_the_cli_logs_by_default_and_reports_it(capsys, tmp_path):
    code = main(["run", "benchmark2d", "--json", "--set", "tf=0.1", "--out-dir", str(tmp_path)])
    log = json.loads(capsys.readouterr().out)["log"]
    assert code == 0 and log["path"].endswith("run.mcap") and log["messages"] >= 600
    assert (tmp_path / "run.mcap").stat().st_size == log["bytes"]


def test_orbit_runs_carry_standard_foxglove_poses_and_transforms(tmp_path):
    from foxglove.messages import (FrameTransform, FrameTransforms, Pose, PoseInFrame, Quaternion,
                                   Timestamp, Vector3)

    scenario = load_scenario("j2formation", {"horizon": "0.05T"})
    res = run_scenario(scenario, tmp_path / "g.npz", log_path=tmp_path / "run.mcap")
    with open(tmp_path / "run.mcap", "rb") as fh:
        logged = [(ch.topic, sc.name, sc.encoding, ch.message_encoding, m.log_time, bytes(m.data))
                  for sc, ch, m in make_reader(fh).iter_messages(log_time_order=False)]
    kinds = {topic: (name, encoding, msg_enc) for topic, name, encoding, msg_enc, *_ in logged}
    assert kinds["/tf"] == ("foxglove.FrameTransforms", "protobuf", "protobuf")
    assert kinds["/poses/chief"] == kinds["/poses/deputy"] == ("foxglove.PoseInFrame", "protobuf",
                                                               "protobuf")
    poses = [(t, data) for topic, *_, t, data in logged if topic == "/poses/deputy"]
    transforms = [data for topic, *_, data in logged if topic == "/tf"]
    assert len(poses) == len(transforms) == res.u.shape[0]
    # the first cycle's messages are exactly the SDK's encoding of the truth's positions (km)
    t0, first = poses[0]
    stamp = Timestamp(sec=t0 // 1_000_000_000, nsec=t0 % 1_000_000_000)
    unit = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
    at = {b: Vector3(**dict(zip("xyz", res.truth_state[0, res.truth_state_names.index(f"{b}_rx"):][:3]
                                   .tolist()))) for b in ("chief", "deputy")}
    assert first == PoseInFrame(timestamp=stamp, frame_id="eci",
                                pose=Pose(position=at["deputy"], orientation=unit)).encode()
    assert transforms[0] == FrameTransforms(transforms=[
        FrameTransform(timestamp=stamp, parent_frame_id="eci", child_frame_id=b,
                       translation=at[b], rotation=unit) for b in ("chief", "deputy")]).encode()


def test_the_bodies_channels_write_what_the_sdks_typed_channels_write(tmp_path):
    """/tf and /poses are written on plain channels with the types' own schemas (cheaper a
    message): schemas, channels and messages are the SDK's typed channels' to the byte."""
    import foxglove
    from foxglove.channels import FrameTransformsChannel, PoseInFrameChannel
    from foxglove.messages import (FrameTransform, FrameTransforms, Pose, PoseInFrame, Quaternion,
                                   Timestamp, Vector3)

    from telemetry.mcap_sink import McapSink

    positions = [{"chief": [7000.0 + i, 1.5 * i, -2.0], "deputy": [7000.2, 0.1 * i, 3.25]}
                 for i in range(5)]
    ours = McapSink(tmp_path / "ours.mcap", {}, epoch_ns=10**18)
    ours.register_bodies(("chief", "deputy"))
    for i, at in enumerate(positions):
        ours.publish_bodies(i * 100_000_000 + 7, at)
    ours.close()

    context = foxglove.Context()
    writer = foxglove.open_mcap(tmp_path / "sdk.mcap", context=context,
                                writer_options=foxglove.mcap.MCAPWriteOptions(
                                    profile="", compression_level=1, compression_threads=0))
    tf = FrameTransformsChannel("/tf", context=context)
    poses = {b: PoseInFrameChannel(f"/poses/{b}", context=context) for b in ("chief", "deputy")}
    unit = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
    for i, at in enumerate(positions):
        t = 10**18 + i * 100_000_000 + 7
        stamp = Timestamp(sec=t // 10**9, nsec=t % 10**9)
        vectors = {b: Vector3(x=p[0], y=p[1], z=p[2]) for b, p in at.items()}
        for b in ("chief", "deputy"):
            poses[b].log(PoseInFrame(timestamp=stamp, frame_id="eci",
                                     pose=Pose(position=vectors[b], orientation=unit)), log_time=t)
        tf.log(FrameTransforms(transforms=[
            FrameTransform(timestamp=stamp, parent_frame_id="eci", child_frame_id=b,
                           translation=vectors[b], rotation=unit) for b in ("chief", "deputy")]),
            log_time=t)
    writer.close()

    def records(path):
        with open(path, "rb") as fh:
            return [(sc.name, sc.encoding, sc.data, ch.topic, ch.message_encoding, ch.metadata,
                     bytes(m.data), m.log_time, m.publish_time, m.sequence)
                    for sc, ch, m in make_reader(fh).iter_messages(log_time_order=False)]

    assert len(records(tmp_path / "ours.mcap")) == 15
    assert records(tmp_path / "ours.mcap") == records(tmp_path / "sdk.mcap")

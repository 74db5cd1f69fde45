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
                    for sc, ch, m in reader.iter_messages(log_time_order=False)]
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
    commands = sorted((seq, t, body) for topic, _, t, seq, body in messages if topic == "/fsw/command")
    assert [seq for seq, _, _ in commands] == list(range(cycles))
    from config.scenario import epoch_ns

    origin = epoch_ns(scenario.cfg.log_epoch)                          # log time = epoch + sim time
    assert [t - origin for _, t, _ in commands] == res.t_ns[:-1].tolist()
    assert [b["t_ns"] for _, _, b in commands] == res.t_ns[:-1].tolist()
    logged_u = np.array([[b["u"]["u1"], b["u"]["u2"]] for _, _, b in commands])
    assert np.array_equal(logged_u, res.u)                               # bit for bit
    truth = sorted((seq, b) for topic, _, _, seq, b in messages if topic == "/truth/state")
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


def test_orbit_runs_carry_foxglove_poses_and_transforms(tmp_path):
    scenario = load_scenario("j2formation", {"horizon": "0.05T"})
    res = run_scenario(scenario, tmp_path / "g.npz", log_path=tmp_path / "run.mcap")
    _, messages = _read(tmp_path / "run.mcap")
    schemas = {topic: name for topic, name, *_ in messages}
    assert schemas["/tf"] == "foxglove.FrameTransform"
    assert schemas["/poses/chief"] == schemas["/poses/deputy"] == "foxglove.PoseInFrame"
    poses = [b for topic, _, _, _, b in messages if topic == "/poses/deputy"]
    assert len(poses) == res.u.shape[0]
    first = poses[0]["pose"]["position"]
    i = res.truth_state_names.index("deputy_rx")
    assert [first["x"], first["y"], first["z"]] == res.truth_state[0, i:i + 3].tolist()

"""Replay: inspect (complete and truncated logs) and bit-for-bit verification."""

import json

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from sim.app.main import main


def _run(capsys, tmp_path, scenario, *extra, name=None):
    log = tmp_path / f"{name or scenario}.mcap"
    code = main(["run", scenario, "--json", "--out", str(log), "--out-dir", str(tmp_path), *extra])
    assert code == 0
    return log, json.loads(capsys.readouterr().out)


def _copy_with(src, dst, change_cycle=None, attachment=None, schema_version=None, drop_topic=None):
    """Rewrite a log, changing the command of one cycle, the attached gain table or the channels'
    schema version, or dropping a channel."""
    with open(src, "rb") as fh, open(dst, "wb") as out:
        reader = make_reader(fh)
        w = Writer(out)
        w.start()
        schemas, channels = {}, {}
        for m in reader.iter_metadata():
            w.add_metadata(m.name, m.metadata)
        for a in reader.iter_attachments():
            w.add_attachment(0, 0, a.name, a.media_type, attachment if attachment else a.data)
        for schema, channel, msg in reader.iter_messages(log_time_order=False):
            if channel.topic == drop_topic:
                continue
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                metadata = dict(channel.metadata)
                if schema_version is not None and "schema_version" in metadata:
                    metadata["schema_version"] = schema_version
                channels[channel.id] = w.register_channel(channel.topic, channel.message_encoding,
                                                          schemas[schema.id], metadata)
            data = msg.data
            if (change_cycle is not None and channel.topic == "/fsw/command"
                    and json.loads(data)["cycle"] == change_cycle):
                body = json.loads(data)
                first = next(iter(body["u"]))
                body["u"][first] = np.nextafter(body["u"][first], np.inf)   # one ulp
                data = json.dumps(body).encode()
            w.add_message(channels[channel.id], msg.log_time, data, msg.publish_time, msg.sequence)
        w.finish()


@pytest.mark.parametrize("scenario, extra", [
    ("benchmark2d", ["--set", "tf=1.0", "--set", "sensor={noise_std=0.01, seed=2}"]),
    ("benchmark2d", ["--set", "tf=0.5", "--controller", "fsdre"]),
    ("rlv", ["--set", "t_max=10.0"]),
    ("rlv", ["--set", "t_max=5.0", "--controller", "fsdre"]),
    ("rlv5", ["--set", "t_max=5.0"]),
    ("rlv5", ["--set", "t_max=3.0", "--controller", "fsdre"]),
    ("j2formation", ["--set", 'horizon="0.1T"']),
    ("j2formation", ["--set", 'horizon="0.05T"', "--controller", "fsdre"]),
    ("consensus", ["--set", "tf=0.5"]),
    ("consensus", ["--set", "tf=0.25", "--controller", "fsdre"]),
])
def test_verify_reproduces_every_command(capsys, tmp_path, scenario, extra):
    log, summary = _run(capsys, tmp_path, scenario, *extra)
    assert main(["verify", str(log), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] and report["cycles_compared"] == summary["cycles"]
    assert report["commands_compared"] == summary["cycles"] * len(summary.get("followers", [0]))


def test_an_altered_command_is_found_and_named(capsys, tmp_path):
    log, _ = _run(capsys, tmp_path, "benchmark2d", "--set", "tf=0.3")
    bad = tmp_path / "altered.mcap"
    _copy_with(log, bad, change_cycle=123)
    assert main(["verify", str(bad), "--json"]) == 4
    mismatch = json.loads(capsys.readouterr().out)["first_mismatch"]
    assert mismatch["cycle"] == 123 and mismatch["field"] == "u.u1"
    assert mismatch["logged"] != mismatch["replayed"]


def test_an_altered_consensus_command_names_the_vehicle(capsys, tmp_path):
    log, summary = _run(capsys, tmp_path, "consensus", "--set", "tf=0.25")
    assert summary["log"]["messages"] > 0
    bad = tmp_path / "altered.mcap"
    _copy_with(log, bad, change_cycle=17)        # the first follower's command of cycle 17
    assert main(["verify", str(bad), "--json"]) == 4
    report = json.loads(capsys.readouterr().out)
    assert report["first_mismatch"]["cycle"] == 17
    assert report["first_mismatch"]["field"].startswith(summary["followers"][0] + ".u.")


def test_a_different_gain_table_is_refused(capsys, tmp_path):
    log, _ = _run(capsys, tmp_path, "benchmark2d", "--set", "tf=0.3")
    other, _ = _run(capsys, tmp_path, "benchmark2d", "--set", "tf=0.3", "--set", "n_terms=4",
                    name="other")
    with open(other, "rb") as fh:
        gains = next(make_reader(fh).iter_attachments()).data
    swapped = tmp_path / "swapped.mcap"
    _copy_with(log, swapped, attachment=gains)
    assert main(["verify", str(swapped)]) == 2
    assert "differs from the expected" in capsys.readouterr().err


def test_inspect_matches_the_run_summary_keys(capsys, tmp_path):
    log, summary = _run(capsys, tmp_path, "benchmark2d", "--set", "tf=0.5")
    assert main(["inspect", str(log), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    for key in ("scenario", "controller", "cycles", "dt"):
        assert info[key] == summary[key], key
    assert info["gain_table"]["hash"] == summary["gain_table"]["hash"]
    assert info["channels"]["/fsw/command"]["messages"] == summary["cycles"]
    assert info["timing"]["median_us"] == pytest.approx(summary["timing"]["median_us"])


def test_inspect_of_a_consensus_log_has_the_run_summary_lists(capsys, tmp_path):
    log, summary = _run(capsys, tmp_path, "consensus", "--set", "tf=0.25")
    assert main(["inspect", str(log), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    for key in ("scenario", "controller", "cycles", "dt", "followers", "cost", "cost_docking",
                "docking"):
        assert info[key] == summary[key], key
    n = len(summary["followers"])
    assert info["channels"]["/fsw/command"]["messages"] == summary["cycles"] * n
    assert info["channels"]["/truth/state"]["messages"] == summary["cycles"] * (n + 1)


def test_plots_for_a_consensus_log(capsys, tmp_path):
    log, _ = _run(capsys, tmp_path, "consensus", "--set", "tf=0.25")
    assert main(["plot", str(log), "--out", str(tmp_path / "fig")]) == 0
    names = sorted(p.name for p in (tmp_path / "fig").glob("*.png"))
    assert names == [f"0_consensus_thetad_{n}.png"
                     for n in ("commands", "docking_error", "timing", "trajectories")]
    assert all((tmp_path / "fig" / n).stat().st_size > 10_000 for n in names)
    # two formation logs together: each log's figures (no command difference to draw; it
    # raised TypeError from the difference loop)
    assert main(["plot", str(log), str(log), "--out", str(tmp_path / "two")]) == 0
    assert len(list((tmp_path / "two").glob("1_consensus_thetad_*.png"))) == 4


def test_inspect_recovers_a_truncated_log_with_a_distinct_exit_code(capsys, tmp_path):
    log, summary = _run(capsys, tmp_path, "benchmark2d", "--set", "tf=1.0", "--flush-every", "50")
    data = log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    assert main(["inspect", str(cut), "--json"]) == 5
    info = json.loads(capsys.readouterr().out)
    assert info["log"]["complete"] is False
    assert 0 < info["log"]["recovered_cycles"] < summary["cycles"]
    assert info["scenario"] == "benchmark2d"


def test_inspect_of_garbage_is_a_clear_error(capsys, tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    assert main(["inspect", str(junk)]) == 2
    assert "no readable MCAP record" in capsys.readouterr().err


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_export_round_trips_the_numbers(capsys, tmp_path, fmt):
    log, summary = _run(capsys, tmp_path, "benchmark2d", "--set", "tf=0.2")
    out = tmp_path / "export"
    assert main(["export", str(log), "--format", fmt, "--out", str(out)]) == 0
    capsys.readouterr()
    with open(log, "rb") as fh:
        logged = sorted((json.loads(m.data)["cycle"], json.loads(m.data)["u"]["u1"])
                        for _, ch, m in make_reader(fh).iter_messages() if ch.topic == "/fsw/command")
    if fmt == "csv":
        import csv
        with open(out / "fsw_command.csv") as fh:
            rows = list(csv.DictReader(fh))
        exported = [(int(r["cycle"]), float(r["u.u1"])) for r in rows]
    else:
        import pyarrow.parquet as pq
        t = pq.read_table(out / "fsw_command.parquet").to_pydict()
        exported = list(zip(t["cycle"], t["u.u1"]))
    assert exported == logged and len(exported) == summary["cycles"]
    assert (out / f"truth_state.{fmt}").is_file() and (out / f"fsw_terms.{fmt}").is_file()


def test_plot_and_compare_produce_figures_and_a_table(capsys, tmp_path):
    a, _ = _run(capsys, tmp_path, "benchmark2d", "--set", "tf=0.5", name="a")
    b, _ = _run(capsys, tmp_path, "benchmark2d", "--set", "tf=0.5", "--controller", "fsdre", name="b")
    out = tmp_path / "plots"
    assert main(["plot", str(a), str(b), "--out", str(out)]) == 0
    pngs = sorted(p.name for p in out.glob("*.png"))
    # per log: states+commands and timing; θ-D also its terms; the overlay; one difference;
    # the seed's figure set of the scenario (one case, both laws)
    assert len(pngs) == 2 + 1 + 2 + 1 + 1 + 1 and "diff_1_vs_0.png" in pngs
    assert "seed_benchmark2d_cases.png" in pngs
    assert "overlay_states_commands.png" in pngs
    assert all((out / p).stat().st_size > 10_000 for p in pngs)
    capsys.readouterr()
    assert main(["compare", str(a), str(b), "--json"]) == 0
    rows = {r["quantity"]: (r["a"], r["b"]) for r in json.loads(capsys.readouterr().out)["rows"]}
    assert rows["controller"] == ("thetad", "fsdre")
    assert rows["timing.median_us"][1] > rows["timing.median_us"][0]


@pytest.mark.slow
def test_plots_for_the_aerospace_scenarios(capsys, tmp_path):
    rlv, _ = _run(capsys, tmp_path, "rlv", "--set", "t_max=5.0")
    rlv5, _ = _run(capsys, tmp_path, "rlv5", "--set", "t_max=5.0")
    j2, _ = _run(capsys, tmp_path, "j2formation", "--set", 'horizon="0.1T"')
    out = tmp_path / "plots"
    assert main(["plot", str(rlv), str(rlv5), str(j2), "--out", str(out)]) == 0
    names = sorted(p.name for p in out.glob("*.png"))
    per_log = ("states_commands", "terms", "timing")
    expected = ([f"0_rlv_thetad_{n}.png" for n in per_log + ("trajectory",)]
                + [f"1_rlv5_thetad_{n}.png" for n in per_log + ("trajectory",)]
                + [f"2_j2formation_thetad_{n}.png" for n in per_log + ("orbits",)]
                + ["diff_1_vs_0.png"]                     # rlv5 − rlv (same controls)
                + ["seed_j2formation_position_error.png"])
    assert names == sorted(expected)
    assert all((out / n).stat().st_size > 10_000 for n in names)


def test_an_unknown_schema_version_is_refused_naming_it(capsys, tmp_path):
    log, _ = _run(capsys, tmp_path, "benchmark2d", "--set", "tf=0.1")
    bad = tmp_path / "v2.mcap"
    _copy_with(log, bad, schema_version="2")
    for command in ("inspect", "verify", "replay"):
        extra = ["--rrd", str(tmp_path / "r.rrd")] if command == "replay" else []
        assert main([command, str(bad), *extra]) == 2
        err = capsys.readouterr().err
        assert "has schema version '2'; this thetad reads version 1" in err


def test_a_missing_channel_is_named(capsys, tmp_path):
    log, _ = _run(capsys, tmp_path, "benchmark2d", "--set", "tf=0.1")
    bad = tmp_path / "nosensor.mcap"
    _copy_with(log, bad, drop_topic="/fsw/sensor")
    assert main(["verify", str(bad)]) == 2
    assert "channel /fsw/sensor missing or empty" in capsys.readouterr().err
    _copy_with(log, bad, drop_topic="/fsw/command")
    assert main(["replay", str(bad), "--rrd", str(tmp_path / "r.rrd")]) == 2
    assert "no /fsw/command messages to replay" in capsys.readouterr().err


def test_a_corrupted_chunk_is_recovered_up_to_it(capsys, tmp_path):
    log, summary = _run(capsys, tmp_path, "benchmark2d", "--set", "tf=1.0", "--flush-every", "100")
    data = bytearray(log.read_bytes())
    at = int(len(data) * 0.85)                 # inside the chunks (the gain table comes first)
    data[at: at + 64] = bytes(64)
    bad = tmp_path / "corrupt.mcap"
    bad.write_bytes(bytes(data))
    assert main(["inspect", str(bad), "--json"]) == 5
    info = json.loads(capsys.readouterr().out)
    assert info["log"]["complete"] is False and info["log"]["error"]
    assert 0 < info["cycles"] < summary["cycles"]
    assert main(["verify", str(bad), "--json"]) == 5        # what was recovered verifies, and
    report = json.loads(capsys.readouterr().out)           # the log is said to be incomplete
    assert report["cycles_compared"] == info["cycles"] and report["ok"] is True
    assert report["complete"] is False


def test_the_timing_report_reads_the_runs_control_steps_from_its_log(tmp_path, capsys):
    """``thetad timing``: the step times the run measured (its summary's), against the budget,
    per log side by side; the loop's lateness for a realtime run; a figure with --plot."""
    import json

    import numpy as np

    from config.scenario import load_scenario
    from replay.log_reader import read_log
    from replay.timing import timing_report
    from sim.app.main import main
    from sim.engine.run import run_scenario

    fast, paced = tmp_path / "fast.mcap", tmp_path / "paced.mcap"
    res = run_scenario(load_scenario("benchmark2d", {"tf": 0.2}), tmp_path / "g.npz",
                       log_path=fast)
    run_scenario(load_scenario("benchmark2d", {"tf": 0.2, "pacing": "realtime"}),
                 tmp_path / "g.npz", design=False, log_path=paced)
    report = timing_report(read_log(fast))
    steps = report["vehicles"][""]
    assert steps["cycles"] == res.u.shape[0] == 200
    assert steps["step_us"]["p50"] == np.median(res.step_ns / 1e3)
    assert steps["budget_us"] == res.budget_ns / 1e3 and steps["over_budget"] == 0
    assert sum(steps["step_hist_us"]["counts"]) == 200
    assert report["pacing"] == "fast" and report["loop"] == {}
    assert main(["timing", str(fast), str(paced), "--json", "--plot",
                 str(tmp_path / "t.png")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["pacing"] for r in out["logs"]] == ["fast", "realtime"]
    assert {"late_cycles", "jitter_p99_us", "lateness_max_us"} <= set(out["logs"][1]["loop"])
    assert (tmp_path / "t.png").stat().st_size > 10_000
    assert main(["timing", str(fast)]) == 0
    assert "step p99 [µs]" in capsys.readouterr().out

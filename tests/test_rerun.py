"""Rerun recordings: entities, timelines (no wall clock), and the wheel's own verifier."""

import subprocess
import sys
from pathlib import Path

import pytest
from rerun.chunk import RrdReader

from sim.engine.run import run_scenario
from config.scenario import load_scenario


def _entities_and_timelines(path):
    entities, timelines = set(), set()
    for chunk in RrdReader(str(path)).stream():
        entities.add(str(chunk.entity_path))
        timelines.update(chunk.timeline_names)
    return entities, timelines


def test_benchmark_recording_has_the_series_and_only_sim_timelines(tmp_path):
    path = tmp_path / "run.rrd"
    run_scenario(load_scenario("benchmark2d", {"tf": 0.2}), tmp_path / "g.npz", rrd_path=path)
    entities, timelines = _entities_and_timelines(path)
    assert {"/state/x1", "/state/x2", "/command/u1", "/command/u2", "/timing/step_us"} <= entities
    assert timelines == {"cycle", "sim_time"}                # no wall-clock timeline
    rerun_cli = Path(sys.executable).parent / "rerun"
    proc = subprocess.run([str(rerun_cli), "rrd", "verify", str(path)], capture_output=True,
                          text=True, timeout=60, env={"RERUN_ANALYTICS": "0", "PATH": ""},
                          check=False)
    assert proc.returncode == 0, proc.stderr


@pytest.mark.slow
def test_rlv_and_orbit_recordings_have_their_trajectory_views(tmp_path):
    run_scenario(load_scenario("rlv", {"t_max": 5.0}), tmp_path / "g1.npz",
                 rrd_path=tmp_path / "rlv.rrd")
    entities, _ = _entities_and_timelines(tmp_path / "rlv.rrd")
    assert "/plots/altitude_over_downrange" in entities
    run_scenario(load_scenario("j2formation", {"horizon": "0.1T"}), tmp_path / "g2.npz",
                 rrd_path=tmp_path / "j2.rrd")
    entities, _ = _entities_and_timelines(tmp_path / "j2.rrd")
    assert {"/orbits/chief/path", "/orbits/deputy/now"} <= entities


def _free_port():
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.fixture
def headless_viewer(tmp_path):
    """The wheel's ``rerun`` as a headless gRPC server that saves what it receives to a file."""
    import os
    import time

    port = _free_port()
    out = tmp_path / "received.rrd"
    rerun_cli = Path(sys.executable).parent / "rerun"
    proc = subprocess.Popen([str(rerun_cli), "--port", str(port), "--save", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "RERUN_ANALYTICS": "0"},
                            start_new_session=True)     # the wrapper starts the real binary
    try:
        import socket

        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                break
            except OSError:
                time.sleep(0.1)
        yield f"rerun+http://127.0.0.1:{port}/proxy", out, _Group(proc)
    finally:
        _Group(proc).terminate()
        proc.wait(timeout=20)


class _Group:
    """The viewer's whole process group (the wrapper script and the binary it starts)."""

    def __init__(self, proc):
        self.proc = proc

    def terminate(self):
        import os
        import signal

        try:
            os.killpg(self.proc.pid, signal.SIGTERM)
        except ProcessLookupError:
            pass

    def wait(self, timeout):
        return self.proc.wait(timeout=timeout)


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:RRD file has no footer")     # the viewer's --save stream
def test_live_stream_reaches_a_viewer_decimated(tmp_path, headless_viewer):
    import time

    url, received, proc = headless_viewer
    res = run_scenario(load_scenario("benchmark2d", {"tf": 0.5}), tmp_path / "g.npz",
                       rerun_connect=url, rerun_every=5)
    live = res.log["rerun_live"]
    # every event of the run: its mode change, and on a loaded machine its budget's (a slip
    # of the 1 ms step budget is an event too), and the cycles' own (none here)
    from telemetry.rerun_layout import cycle_events
    published = (len(res.mode_changes) + len(res.budget_events or [])
                 + len(cycle_events(range(len(res.guard)), res.t_ns, res.guard, res.events)))
    assert live == {"url": url, "every": 5, "offered": 500, "sent": 100, "dropped": 0,
                    "decimated": 400, "events": published, "events_dropped": 0, "error": None}
    assert published >= 1

    def seen():
        """(rows of /command/u1, whether the mode change is in the events) the viewer saved."""
        rows, texts = 0, []
        try:
            for chunk in RrdReader(str(received)).stream():
                if str(chunk.entity_path) == "/command/u1":
                    rows += chunk.to_record_batch().num_rows
            texts = _texts(received)
        except Exception:                         # the file still being written
            return 0, False
        return rows, any("boot -> active" in t for t in texts)

    # the viewer saves what it receives as it arrives: wait for it (a loaded machine is slow)
    deadline = time.monotonic() + 30
    while seen() != (100, True) and time.monotonic() < deadline:
        time.sleep(0.25)
    proc.terminate()
    proc.wait(timeout=20)
    # every kept cycle's row, and the events log as the recording has it (the mode change)
    assert seen() == (100, True)


def test_an_unreachable_viewer_costs_drops_not_the_run(tmp_path):
    import time

    url = f"rerun+http://127.0.0.1:{_free_port()}/proxy"
    t0 = time.perf_counter()
    res = run_scenario(load_scenario("benchmark2d", {"tf": 0.3}), tmp_path / "g.npz",
                       rerun_connect=url)
    live = res.log["rerun_live"]
    assert res.u.shape[0] == 300 and live["dropped"] == 300 and live["sent"] == 0
    assert "unreachable" in live["error"] and url in live["error"]
    assert time.perf_counter() - t0 < 30


@pytest.mark.slow
@pytest.mark.parametrize("scenario, extra", [("rlv", ["--set", "t_max=3.0"]),
                                             ("j2formation", ["--set", 'horizon="0.05T"'])])
def test_replay_writes_the_live_runs_entities(tmp_path, scenario, extra):
    from sim.app.main import main

    log, live, replayed = tmp_path / "run.mcap", tmp_path / "live.rrd", tmp_path / "replay.rrd"
    assert main(["run", scenario, "--out", str(log), "--rrd", str(live), "--out-dir",
                 str(tmp_path), "--json", *extra]) == 0
    assert main(["replay", str(log), "--rrd", str(replayed), "--json"]) == 0
    a, ta = _entities_and_timelines(live)
    b, tb = _entities_and_timelines(replayed)
    assert a == b and ta == tb
    assert ta - {"downrange_ft"} == {"cycle", "sim_time"}      # no wall clock; the RLV's X


def test_consensus_recordings_have_every_vehicle(tmp_path, capsys):
    import json

    from sim.app.main import main

    rrd = tmp_path / "c.rrd"
    assert main(["run", "consensus", "--set", "tf=0.1", "--out-dir", str(tmp_path), "--rrd",
                 str(rrd), "--json"]) == 0
    followers = json.loads(capsys.readouterr().out)["followers"]
    entities, _ = _entities_and_timelines(rrd)
    for v in ["leader", *followers]:
        assert f"/state/{v}/rx" in entities
    assert f"/command/{followers[0]}/ax" in entities and "/command/leader/ax" not in entities
    # the formation in 3-D converging on the leader, and each follower's docking error
    for v in followers:
        assert {f"/orbits/{v}/now", f"/orbits/{v}/path", f"/docking/{v}"} <= entities
    titles, _ = _view_titles_and_ranges(rrd)
    assert "the formation converging on the leader (3-D)" in titles
    assert f"docking error ‖r_i − r_leader‖: {', '.join(followers)} [R]" in titles
    assert "truth: 12 signals [R]" in titles and "truth: 12 signals [R/TU]" in titles


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_live_replay_paced_by_speed(tmp_path, capsys, headless_viewer):
    import json
    import time

    from sim.app.main import main

    url, received, proc = headless_viewer
    log = tmp_path / "run.mcap"
    assert main(["run", "benchmark2d", "--set", "tf=0.5", "--out", str(log), "--out-dir",
                 str(tmp_path), "--json"]) == 0
    capsys.readouterr()
    assert main(["replay", str(log), "--rerun-connect", url, "--speed", "1", "--json"]) == 0
    live = json.loads(capsys.readouterr().out)["live"]
    assert live["sent"] == 500 and live["dropped"] == 0 and live["error"] is None
    assert 0.45 <= live["wall_s"] < 10                     # paced at 1x the 0.5 s simulated
    time.sleep(1.0)
    proc.terminate()
    proc.wait(timeout=20)
    entities, _ = _entities_and_timelines(received)
    assert {"/state/x1", "/command/u2", "/timing/step_us"} <= entities


def _view_titles_and_ranges(path):
    """The default blueprint's view titles, and how many views carry visible time ranges."""
    reader = RrdReader(str(path))
    titles, ranged = [], 0
    for chunk in reader.stream(store=reader.blueprints()[0]):
        batch = chunk.to_record_batch()
        if "ViewBlueprint:display_name" in batch.schema.names:
            titles += [v[0] for v in batch.column("ViewBlueprint:display_name").to_pylist()]
        if "VisibleTimeRanges:ranges" in batch.schema.names:
            ranged += batch.num_rows
    return titles, ranged


def _texts(path, entity="/events"):
    out = []
    for chunk in RrdReader(str(path)).stream():
        if str(chunk.entity_path) == entity:
            out += [t[0] for t in chunk.to_record_batch().to_pydict()["TextLog:text"]]
    return out


def test_views_are_physical_groups_with_units_over_the_whole_run_and_events_are_logged(tmp_path):
    from replay.log_reader import read_log
    from replay.rerun_replay import replay_to_rrd

    path = tmp_path / "rlv.rrd"
    run_scenario(load_scenario("rlv", {"t_max": 2.0}), tmp_path / "g.npz", rrd_path=path,
                 log_path=tmp_path / "rlv.mcap")
    titles, ranged = _view_titles_and_ranges(path)
    for title in ("truth: v [ft/s]", "truth: gamma, alpha [rad] with the touchdown band",
                  "truth: h [ft] with the touchdown band",
                  "command: alpha_rate [rad/s]", "control step: step_us [µs]",
                  "θ-D term size ‖θⁿTn‖_F: T0, T1, T2",
                  "θ-D terms' shares of the command: alpha_rate [rad/s]",
                  "events (guard, budget, modes, faults)"):
        assert title in titles, title
    series_views = [t for t in titles if ":" in t]
    assert ranged >= len(series_views)               # every time series shows the whole run
    reader = RrdReader(str(path))                    # the views in tabs by kind of signal
    containers = set()
    for chunk in reader.stream(store=reader.blueprints()[0]):
        batch = chunk.to_record_batch()
        if "ContainerBlueprint:display_name" in batch.schema.names:
            containers |= {v[0] for v in batch.column("ContainerBlueprint:display_name")
                           .to_pylist() if v}
    assert {"vehicle", "θ-D terms", "flight software"} <= containers
    entities, timelines = _entities_and_timelines(path)
    assert {"/terms_norm/T1", "/terms_share/T2/alpha_rate", "/events"} <= entities
    # over downrange, as the seed's figures: a timeline of its own, the default one, and the
    # touchdown bands (|h| ≤ 1 ft, |γ| < 1° at X_f) drawn on it
    assert "downrange_ft" in timelines
    assert {"/goal/h/low", "/goal/h/high", "/goal/gamma/low", "/goal/gamma/high"} <= entities
    assert any(t.startswith("mode: boot -> active") for t in _texts(path))
    # `thetad replay` of the run's log makes the same views and events
    replayed = tmp_path / "replayed.rrd"
    replay_to_rrd(read_log(tmp_path / "rlv.mcap"), replayed)
    assert sorted(_view_titles_and_ranges(replayed)[0]) == sorted(titles)
    assert _texts(replayed) == _texts(path)


def test_guard_truncations_are_events_and_orbit_bodies_get_views_of_their_own(tmp_path):
    path = tmp_path / "case3.rrd"
    run_scenario(load_scenario("benchmark2d", {"tf": 0.2, "x0": [10.0, 10.0]}),
                 tmp_path / "g.npz", rrd_path=path)
    texts = _texts(path)
    assert "guard: none → truncated" in texts      # x0 = [10, 10]: the series diverges there
    from telemetry.rerun_layout import layout_for

    layout = layout_for(["chief_rx", "chief_ry", "chief_rz", "deputy_rx", "deputy_ry",
                         "deputy_rz"], ["ux"], (),
                        {"truth_state": {f"{b}_r{c}": "km" for b in ("chief", "deputy")
                                         for c in "xyz"}, "control": {"ux": "km/s^2"}})
    titles = [title for title, _ in layout.views]
    assert "truth: chief_rx, chief_ry, chief_rz [km]" in titles
    assert "truth: deputy_rx, deputy_ry, deputy_rz [km]" in titles   # 7000 km vs the 50-km offset


def test_several_logs_replay_into_one_file_as_named_recordings_of_their_own(tmp_path, capsys):
    import json

    from sim.app.main import main
    from tests.conftest import rlv_logs_of_both_laws

    logs = [str(p) for p in rlv_logs_of_both_laws(tmp_path, capsys, 1.0)]
    both = tmp_path / "both.rrd"
    assert main(["replay", *logs, "--rrd", str(both), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["rrd"]["recordings"] == 2 and report["log"] == logs[0]
    reader = RrdReader(str(both))
    stores = reader.recordings()
    assert len({s.recording_id for s in stores}) == 2          # side by side, not merged
    names = set()
    for store in stores:
        for chunk in reader.stream(store=store):
            if str(chunk.entity_path) == "/__properties":
                names.update(n[0] for n in chunk.to_record_batch().to_pydict()["RecordingInfo:name"])
    assert {n.split(" / ")[1] for n in names} == {"thetad", "fsdre"}
    assert names == {x["recording"] for x in report["logs"]}


def test_the_j2_recording_shows_the_formation_in_lvlh_beside_its_reference(tmp_path):
    """The deputy in the chief's LVLH frame and the reference PCO (3-D, seed Fig. 4.26), the
    position-error norm in m (Figs. 4.27–4.29), the flight model's state as the tracking error."""
    import numpy as np

    from config.plan import plan_of

    from sim.engine.boot import initial_state

    path = tmp_path / "j2.rrd"
    scenario = load_scenario("j2formation", {"horizon": "0.05T"})
    run_scenario(scenario, tmp_path / "g.npz", rrd_path=path)
    entities, _ = _entities_and_timelines(path)
    assert {"/lvlh/deputy/path", "/lvlh/reference/path", "/lvlh/deputy/now",
            "/error/position", "/orbits/earth"} <= entities          # the Earth to scale
    titles, _ = _view_titles_and_ranges(path)
    assert "tracking error ‖ρ − ρ_d‖ [m]" in titles
    assert "deputy in the chief's LVLH frame, reference PCO" in titles
    first = {}
    for chunk in RrdReader(str(path)).stream():
        name = str(chunk.entity_path)
        if name in ("/error/position", "/model/ex") and name not in first:
            first[name] = chunk.to_record_batch().to_pydict()["Scalars:scalars"][0][0]
    e0 = initial_state(plan_of(load_scenario("j2formation", {"horizon": "0.05T"})))
    assert abs(first["/error/position"] - np.linalg.norm(e0[:3]) * 1e3) < 1e-6   # 81.5 km
    assert abs(first["/model/ex"] - e0[0]) < 1e-9                                # e, not ρ


def test_a_long_run_is_decimated_in_its_recording_and_says_so(tmp_path):
    import numpy as np

    from telemetry.rerun_layout import layout_for
    from telemetry.rerun_sink import decimation, write_rrd

    n = 2501
    layout = layout_for(["x"], ["u"], ())
    rows = np.column_stack([np.arange(n, dtype=float), np.zeros(n), np.ones(n)])
    every = write_rrd(tmp_path / "long.rrd", layout, np.arange(n), np.arange(n) * 1_000_000,
                      rows, max_rows=1000)
    assert every == decimation(n, 1000) == 3
    values = []
    for chunk in RrdReader(str(tmp_path / "long.rrd")).stream():
        if str(chunk.entity_path) == "/state/x":
            values += [v[0] for v in chunk.to_record_batch().to_pydict()["Scalars:scalars"]]
    assert values[:3] == [0.0, 3.0, 6.0] and values[-1] == n - 1     # every 3rd, and the last
    assert any(t.startswith("decimated: 1 cycle in 3 of 2501 shown") for t in
               _texts(tmp_path / "long.rrd"))


def test_a_run_on_an_estimator_shows_its_error_bounds_innovation_and_nees(tmp_path, capsys):
    """The estimator's tab: per state x̂ − x between ±3σ, the innovation, the NEES with its
    χ²(n) band; live and replayed recordings have the same entities, and the replayed rows'
    NEES is the run's (its mean the summary's ``nees_mean``)."""
    import json

    import numpy as np

    from replay.log_reader import read_log
    from replay.rerun_replay import log_rows
    from sim.app.main import main

    log, live, replayed = tmp_path / "run.mcap", tmp_path / "live.rrd", tmp_path / "replay.rrd"
    assert main(["run", "rlv", "--set", "t_max=4.0", "--set", 'estimator="thetad"', "--set",
                 "sensor={noise_std=[1.0, 0.002, 2.0, 0.002], seed=3}", "--out", str(log),
                 "--rrd", str(live), "--out-dir", str(tmp_path), "--json"]) in (0, 1)
    summary = json.loads(capsys.readouterr().out)
    assert main(["replay", str(log), "--rrd", str(replayed), "--json"]) == 0
    a, _ = _entities_and_timelines(live)
    b, _ = _entities_and_timelines(replayed)
    assert a == b
    for name in ("v", "gamma", "h", "alpha"):
        assert {f"/estimate_error/{name}", f"/estimate_bound/{name}/high",
                f"/estimate_bound/{name}/low", f"/innovation/{name}"} <= a
    assert {"/nees/nees", "/nees/low", "/nees/high"} <= a
    layout, _, _, rows = log_rows(read_log(log))
    nees = rows[:, layout.series["nees"]["nees"]]
    low, high = rows[0, layout.series["nees"]["low"]], rows[0, layout.series["nees"]["high"]]
    assert (low, high) == pytest.approx((0.4844, 11.1433), abs=1e-4)     # χ²(4), 95 %
    assert np.mean(nees) == pytest.approx(summary["estimation"]["nees_mean"], rel=1e-9)
    error = rows[:, layout.series["estimate_error"]["h"]]
    bound = rows[:, layout.series["estimate_bound"]["h/high"]]
    assert np.all(bound > 0) and np.mean(np.abs(error) < bound) > 0.95

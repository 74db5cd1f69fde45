"""Rerun recordings: entities, timelines (no wall clock), and the wheel's own verifier."""

import subprocess
import sys
from pathlib import Path

import pytest
from rerun.chunk import RrdReader

from sim.harness import run_scenario
from sim.recording import save_recording
from sim.scenario import load_scenario


def _entities_and_timelines(path):
    entities, timelines = set(), set()
    for chunk in RrdReader(str(path)).stream():
        entities.add(str(chunk.entity_path))
        timelines.update(chunk.timeline_names)
    return entities, timelines


def test_benchmark_recording_has_the_series_and_only_sim_timelines(tmp_path):
    res = run_scenario(load_scenario("benchmark2d", {"tf": 0.2}), tmp_path / "g.npz")
    path = tmp_path / "run.rrd"
    save_recording(res, path)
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
    rlv = run_scenario(load_scenario("rlv", {"t_max": 5.0}), tmp_path / "g1.npz")
    save_recording(rlv, tmp_path / "rlv.rrd")
    entities, _ = _entities_and_timelines(tmp_path / "rlv.rrd")
    assert "/plots/altitude_over_downrange" in entities
    j2 = run_scenario(load_scenario("j2formation", {"horizon": "0.1T"}), tmp_path / "g2.npz")
    save_recording(j2, tmp_path / "j2.rrd")
    entities, _ = _entities_and_timelines(tmp_path / "j2.rrd")
    assert {"/orbits/chief/path", "/orbits/deputy/now"} <= entities

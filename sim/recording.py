"""Build a Rerun recording of a run (:mod:`telemetry.rerun_sink`) from its RunResult."""

from __future__ import annotations

import os

import numpy as np

from sim.harness import RunResult
from telemetry.rerun_sink import RecordingData, write_rrd


def recording_data(result: RunResult) -> RecordingData:
    """Series of states, commands, errors and timing; the RLV's h over X; orbits in 3-D."""
    plant = result.scenario.plant
    k = result.u.shape[0]
    truth = result.truth_state[:k]
    series = {
        "state": {n: truth[:, i] for i, n in enumerate(result.truth_state_names)},
        "command": {n: result.u[:, i] for i, n in enumerate(plant.control_names)},
        "timing": {"step_us": result.step_ns / 1e3},
    }
    if plant.state_names != result.truth_state_names and result.x.shape[1] >= plant.n:
        series["model"] = {n: result.x[:k, i] for i, n in enumerate(plant.state_names)
                           if i < result.x.shape[1]}
    plots, orbits = {}, {}
    names = list(result.truth_state_names)
    if "X" in names and "h" in names:
        plots["altitude_over_downrange"] = np.column_stack([truth[:, names.index("X")],
                                                            truth[:, names.index("h")]])
    if "chief_rx" in names:
        for body in ("chief", "deputy"):
            i = names.index(f"{body}_rx")
            orbits[body] = truth[:, i:i + 3]
    return RecordingData(cycles=np.arange(k), sim_time_ns=result.t_ns[:k], series=series,
                         plots_2d=plots, trajectories_3d=orbits)


def save_recording(result: RunResult, path: str | os.PathLike[str]) -> None:
    """Write the run's .rrd."""
    write_rrd(path, recording_data(result), recording_id=result.table_hash[:16])

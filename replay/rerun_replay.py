"""``thetad replay LOG --rrd OUT.rrd | --rerun-connect URL [--speed X]``: a log re-streamed to Rerun.

The rows are rebuilt from the log's channels (truth state, command, step time; the flight-model
group from the logged sensor frame, i.e. what the flight software saw) with the layout and
blueprint of a live run (:mod:`telemetry.rerun_layout`). Multi-vehicle logs (consensus) get one entity per
vehicle and name: ``state/<vehicle>/<name>``, ``command/<vehicle>/<name>``.
"""

from __future__ import annotations

import json
import os
import time
from typing import Any

import numpy as np

from replay.log_reader import LogError, RunLog
from telemetry.rerun_sink import Layout, LiveStream, write_rrd


def recording_id(log: RunLog) -> str | None:
    """The run's recording id (:func:`config.assembly.config_id` of its logged configuration):
    the same as the live run's and its saved .rrd's."""
    from config.assembly import config_id

    config = log.run.get("config")
    return config_id(config) if config else None


def _by_cycle(log: RunLog, topic: str, vehicle: str | None) -> dict[int, dict[str, Any]]:
    return {m["cycle"]: m for m in log.messages.get(topic, []) if m.get("vehicle") == vehicle}


def _plant(log: RunLog):
    from config.scenario import load_scenario
    from replay.verify import scenario_source

    run = log.run
    if "config" not in run:
        raise LogError(f"log '{log.path}': run metadata has no 'config'")
    return load_scenario(scenario_source(run), json.loads(run["config"])).plant


def log_rows(log: RunLog) -> tuple[Layout, np.ndarray, np.ndarray, np.ndarray]:
    """(layout, cycles, sim times ns, rows) of a log, one row per cycle with a command.

    Raises LogError when the log has no commands, or no states (truth or sensor)."""
    from telemetry.rerun_layout import layout_for, model_names_of

    vehicles = list(dict.fromkeys(m.get("vehicle") for m in log.messages.get("/fsw/command", [])))
    if not vehicles:
        raise LogError(f"log '{log.path}': no /fsw/command messages to replay")
    plant = _plant(log)
    # the truth's state; a flight process's own log (hil-fsw) has none: its frames stand in
    state_topic, field = (("/truth/state", "state") if log.messages.get("/truth/state")
                          else ("/fsw/sensor", "x"))
    observed = list(dict.fromkeys(m.get("vehicle") for m in log.messages.get(state_topic, [])))
    if not observed:
        raise LogError(f"log '{log.path}': no /truth/state or /fsw/sensor messages to replay")
    commands = {v: _by_cycle(log, "/fsw/command", v) for v in vehicles}
    cycles = sorted(set.intersection(*(set(c) for c in commands.values())))
    truths = {v: {k: {"state": m[field]} for k, m in _by_cycle(log, state_topic, v).items()}
              for v in observed}
    cycles = [k for k in cycles if all(k in truths[v] for v in observed)]
    timing = _by_cycle(log, "/fsw/timing", vehicles[0])
    sensor = _by_cycle(log, "/fsw/sensor", vehicles[0])
    first_truth = truths[observed[0]][cycles[0]]["state"]
    truth_names = list(first_truth)
    if vehicles == [None]:
        model = model_names_of(plant.state_names, truth_names)
        layout = layout_for(truth_names, plant.control_names, model)
        table = [_values(truths[None][k]["state"]) + _values(commands[None][k]["u"])
                 + [timing.get(k, {}).get("step_ns", np.nan) / 1e3]
                 + (_values(sensor[k]["x"])[: len(model)] if model else []) for k in cycles]
    else:
        layout = layout_for([f"{v}/{n}" for v in observed for n in truth_names],
                            [f"{v}/{n}" for v in vehicles for n in plant.control_names], ())
        table = [sum((_values(truths[v][k]["state"]) for v in observed), [])
                 + sum((_values(commands[v][k]["u"]) for v in vehicles), [])
                 + [timing.get(k, {}).get("step_ns", np.nan) / 1e3] for k in cycles]
    rows = np.array(table, dtype=float)
    t_ns = np.array([commands[vehicles[0]][k]["t_ns"] for k in cycles], dtype=np.int64)
    return layout, np.asarray(cycles, dtype=np.int64), t_ns, rows


def _values(named: dict[str, Any]) -> list[float]:
    return [np.nan if v is None else float(v) for v in named.values()]


def replay_to_rrd(log: RunLog, path: str | os.PathLike[str]) -> int:
    """Write the log as an .rrd; returns the number of cycles written."""
    layout, cycles, t_ns, rows = log_rows(log)
    write_rrd(path, layout, cycles, t_ns, rows,
              recording_id=recording_id(log))
    return len(cycles)


def replay_live(log: RunLog, url: str, speed: float = 1.0, every: int = 1) -> dict:
    """Stream the log to the viewer at ``url``, paced at ``speed`` × simulated time
    (``speed = 0``: as fast as possible); returns the stream's counters and the wall time."""
    if not (speed >= 0 and np.isfinite(speed)):
        raise ValueError(f"--speed {speed!r}: expected a number >= 0 (0: as fast as possible)")
    layout, cycles, t_ns, rows = log_rows(log)
    stream = LiveStream(url, layout, every=every, capacity=max(4096, len(cycles) + 1),
                        recording_id=recording_id(log))
    start = time.perf_counter()
    for k, t, row in zip(cycles, t_ns, rows):
        if speed > 0:
            lag = (t - t_ns[0]) / 1e9 / speed - (time.perf_counter() - start)
            if lag > 0:
                time.sleep(lag)
        stream.offer(int(k), int(t), row)
    stats = stream.close()
    return {**stats, "cycles": len(cycles), "wall_s": time.perf_counter() - start, "speed": speed}

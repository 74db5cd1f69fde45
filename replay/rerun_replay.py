"""``thetad replay LOG [LOG …] --rrd OUT.rrd | --rerun-connect URL [--speed X]``: logs re-streamed
to Rerun, each as a recording of its own (its id the run's configuration id, its name scenario /
controller / id), so that several runs open side by side in one viewer.

The rows are rebuilt from the log's channels (truth state, command, step time; the flight-model
group from the logged sensor frame, i.e. what the flight software saw) with the layout and
blueprint of a live run (:mod:`telemetry.rerun_layout`). Multi-vehicle logs (consensus) get one entity per
vehicle and name: ``state/<vehicle>/<name>``, ``command/<vehicle>/<name>``.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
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
    from replay.log_scenario import scenario_of

    return scenario_of(log).plant


@dataclass(frozen=True)
class _Streams:
    """A log's per-vehicle messages by cycle, on the cycles every vehicle has a command and a
    state for: what :func:`log_rows` makes rows of."""

    vehicles: list           # the commanded vehicles (None: the one vehicle of a plant run)
    observed: list           # the vehicles with a state (a formation's leader first)
    cycles: list[int]
    commands: dict           # vehicle -> cycle -> /fsw/command message
    states: dict             # vehicle -> cycle -> the state (name -> value)
    timing: dict             # cycle -> the first vehicle's /fsw/timing message
    sensor: dict             # cycle -> the first vehicle's /fsw/sensor message

    @property
    def truth_names(self) -> list[str]:
        return list(self.states[self.observed[0]][self.cycles[0]])

    def step_ns(self, k: int) -> float:
        return self.timing.get(k, {}).get("step_ns", np.nan)


def _streams(log: RunLog) -> _Streams:
    """The log's streams (:class:`_Streams`). Raises LogError when the log has no commands, or
    no states (truth or sensor)."""
    vehicles = list(dict.fromkeys(m.get("vehicle") for m in log.messages.get("/fsw/command", [])))
    if not vehicles:
        raise LogError(f"log '{log.path}': no /fsw/command messages to replay")
    # the truth's state; a flight process's own log (hil-fsw) has none: its frames stand in
    state_topic, field = (("/truth/state", "state") if log.messages.get("/truth/state")
                          else ("/fsw/sensor", "x"))
    observed = list(dict.fromkeys(m.get("vehicle") for m in log.messages.get(state_topic, [])))
    if not observed:
        raise LogError(f"log '{log.path}': no /truth/state or /fsw/sensor messages to replay")
    commands = {v: _by_cycle(log, "/fsw/command", v) for v in vehicles}
    states = {v: {k: m[field] for k, m in _by_cycle(log, state_topic, v).items()}
              for v in observed}
    cycles = [k for k in sorted(set.intersection(*(set(c) for c in commands.values())))
              if all(k in states[v] for v in observed)]
    return _Streams(vehicles, observed, cycles, commands, states,
                    _by_cycle(log, "/fsw/timing", vehicles[0]),
                    _by_cycle(log, "/fsw/sensor", vehicles[0]))


def log_rows(log: RunLog) -> tuple[Layout, np.ndarray, np.ndarray, np.ndarray]:
    """(layout, cycles, sim times ns, rows) of a log, one row per cycle with a command: a plant
    run's rows as its live run makes them (:class:`telemetry.rerun_layout.RunRows`, from the
    logged truth state, command, step time, frame and terms), a formation's one entity per
    vehicle and name.

    Raises LogError when the log has no commands, or no states (truth or sensor)."""
    streams = _streams(log)
    plant = _plant(log)
    if streams.vehicles == [None]:
        layout, cycles, table = _plant_rows(log, streams, plant)
    else:
        layout, cycles, table = _formation_rows(log, streams, plant)
    rows = np.array(table, dtype=float)
    first = streams.commands[streams.vehicles[0]]
    t_ns = np.array([first[k]["t_ns"] for k in cycles], dtype=np.int64)
    return layout, np.asarray(cycles, dtype=np.int64), t_ns, rows


def _plant_rows(log: RunLog, streams: _Streams, plant):
    """(layout, cycles, rows) of a one-vehicle log."""
    from telemetry.rerun_layout import RunRows

    cycles, terms = streams.cycles, _by_cycle(log, "/fsw/terms", None)
    n_terms = (len(terms[cycles[0]]["term_norms"])
               if log.run.get("controller") == "thetad" and cycles[0] in terms else 1)
    if n_terms > 1:
        cycles = [k for k in cycles if k in terms]
    goal = json.loads(log.run["goal_limits"]) if "goal_limits" in log.run else None
    frame = (log.messages.get("/truth/state") or [{}])[0].get("frame")
    estimates = _by_cycle(log, "/fsw/estimate", None)
    names = list(next(iter(estimates.values()))["x"]) if estimates else []
    rows_of = RunRows(plant, streams.truth_names, _units(log), n_terms, goal,
                      _central_radius(frame), names)
    shown, sensor = rows_of.n_model > 0, streams.sensor    # frames feed the flight-model group
    table = [rows_of.row(_values(streams.states[None][k]), _values(streams.commands[None][k]["u"]),
                         streams.step_ns(k),
                         np.array(_values(sensor[k]["x"])) if shown else None,
                         sensor[k]["t_ns"] * 1e-9 if shown else 0.0,
                         *(_terms_of(terms[k]) if n_terms > 1 else (None, None)),
                         _estimate_of(estimates.get(k)) if rows_of.shows_estimate else None)
             for k in cycles]
    return rows_of.layout, cycles, table


def _estimate_of(message) -> tuple | None:
    """(x̂, P, innovation) of a logged ``/fsw/estimate`` message (None: no message; a value the
    log holds as null, NaN)."""
    if message is None:
        return None
    P = np.array([[np.nan if v is None else float(v) for v in row] for row in message["P"]])
    return (np.array(_values(message["x"]), dtype=float), P,
            np.array(_values(message["innovation"]), dtype=float))


def _formation_rows(log: RunLog, streams: _Streams, plant):
    """(layout, cycles, rows) of a formation's log: every vehicle's state and command, the
    step time, each follower's distance to the leader."""
    from telemetry.rerun_layout import layout_for

    units, observed, vehicles = _units(log), streams.observed, streams.vehicles
    prefixed = {"truth_state": {f"{v}/{n}": u for v in observed
                                for n, u in units.get("truth_state", {}).items()},
                "control": {f"{v}/{n}": u for v in vehicles
                            for n, u in units.get("control", {}).items()}}
    leader = observed[0]
    followers = [v for v in vehicles if v != leader]
    layout = layout_for([f"{v}/{n}" for v in observed for n in streams.truth_names],
                        [f"{v}/{n}" for v in vehicles for n in plant.control_names], (),
                        prefixed, docking=followers)

    def position(v, k):
        return np.array(_values(streams.states[v][k])[:3])

    table = [sum((_values(streams.states[v][k]) for v in observed), [])
             + sum((_values(streams.commands[v][k]["u"]) for v in vehicles), [])
             + [streams.step_ns(k) / 1e3]
             + [float(np.linalg.norm(position(v, k) - position(leader, k))) for v in followers]
             for k in streams.cycles]
    return layout, streams.cycles, table


def _values(named: dict[str, Any]) -> list[float]:
    return [np.nan if v is None else float(v) for v in named.values()]


def _terms_of(message: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """(‖θⁿTn‖ per term, each term's share of each command) of a /fsw/terms message (a
    non-finite number logged as null: NaN)."""
    def floats(values):
        return np.array([np.nan if v is None else float(v) for v in values], dtype=float)
    return (floats(message["term_norms"]),
            np.array([floats(row) for row in message["contributions"]], dtype=float))


def _central_radius(frame: str | None) -> float | None:
    """The Earth's radius (km) for a truth logged in ECI (drawn to scale with the orbits)."""
    if frame == "ECI":
        from fsw.orbital import RE_KM

        return RE_KM
    return None


def _units(log: RunLog) -> dict[str, dict[str, str]]:
    try:
        return json.loads(log.run.get("units", "{}"))
    except ValueError:
        return {}


def log_events(log: RunLog, cycles: np.ndarray) -> list[tuple[int, int, str, str]]:
    """The run's events for the timeline (:func:`telemetry.rerun_layout.cycle_events` of the
    logged guard codes and step events, and the logged /fsw/events), in cycle order."""
    from telemetry.rerun_layout import cycle_events

    vehicle = None
    terms = _by_cycle(log, "/fsw/terms", vehicle)
    timing = _by_cycle(log, "/fsw/timing", vehicle)
    ks = [int(k) for k in cycles if k in terms]
    out = cycle_events(ks, [terms[k]["t_ns"] for k in ks], [terms[k]["guard"] for k in ks],
                       [timing.get(k, {}).get("event", "none") for k in ks])
    for m in log.messages.get("/fsw/events", []):
        out.append((int(m["cycle"]), int(m["t_ns"]), "INFO" if m["kind"] == "mode" else "WARN",
                    (f"{m['vehicle']}: " if "vehicle" in m else "") + f"{m['kind']}: {m['detail']}"))
    return sorted(out)


def recording_name(log: RunLog) -> str:
    """The name the viewer shows for a run: scenario / controller / configuration id."""
    run = log.run
    return (f"{run.get('scenario', '?')} / {run.get('controller', '?')} / "
            f"{(recording_id(log) or '?')[:8]}")


def replay_to_rrd(logs: RunLog | list[RunLog], path: str | os.PathLike[str]) -> int:
    """Write the log, or several logs as recordings of their own in one file (merged by the
    Rerun wheel's ``rerun rrd merge``), as an .rrd; returns the number of cycles written."""
    if isinstance(logs, RunLog):
        layout, cycles, t_ns, rows = log_rows(logs)
        write_rrd(path, layout, cycles, t_ns, rows, recording_id=recording_id(logs),
                  events=log_events(logs, cycles), name=recording_name(logs))
        return len(cycles)
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    total = 0
    with tempfile.TemporaryDirectory() as tmp:
        parts = []
        for i, log in enumerate(logs):
            parts.append(Path(tmp) / f"{i}.rrd")
            total += replay_to_rrd(log, parts[-1])
        cli = Path(sys.executable).parent / "rerun"
        proc = subprocess.run([str(cli if cli.exists() else "rerun"), "rrd", "merge",
                               *map(str, parts), "-o", str(path)],
                              capture_output=True, text=True, timeout=300,
                              env={**os.environ, "RERUN_ANALYTICS": "0"}, check=False)
        if proc.returncode != 0:
            raise LogError(f"replay: merging {len(logs)} recordings into '{path}' failed: "
                           f"{proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else ''}")
    return total


def replay_live(log: RunLog, url: str, speed: float = 1.0, every: int = 1) -> dict:
    """Stream the log to the viewer at ``url``, paced at ``speed`` × simulated time
    (``speed = 0``: as fast as possible); returns the stream's counters and the wall time."""
    if not (speed >= 0 and np.isfinite(speed)):
        raise ValueError(f"--speed {speed!r}: expected a number >= 0 (0: as fast as possible)")
    layout, cycles, t_ns, rows = log_rows(log)
    stream = LiveStream(url, layout, every=every, capacity=max(4096, len(cycles) + 1),
                        recording_id=recording_id(log), name=recording_name(log))
    start = time.perf_counter()
    for k, t, row in zip(cycles, t_ns, rows):
        if speed > 0:
            lag = (t - t_ns[0]) / 1e9 / speed - (time.perf_counter() - start)
            if lag > 0:
                time.sleep(lag)
        stream.offer(int(k), int(t), row)
    stats = stream.close()
    return {**stats, "cycles": len(cycles), "wall_s": time.perf_counter() - start, "speed": speed}

"""A Rerun recording (.rrd) of the run with its default blueprint (:func:`telemetry.rerun_sink.
write_rrd`), in the layout of a live stream and of ``thetad replay``."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from config.assembly import config_id, config_json
from fsw.errors import ConfigError
from fsw.estimation.base import estimate_names
from sim.engine.loop import LoopRun, Vehicle, VehicleCycle
from telemetry.rerun_layout import RunRows, cycle_events
from telemetry.rerun_sink import write_rrd


def terms_shown(scenario) -> int:
    """How many θ-D terms a recording shows (1, none shown, for the FSDRE)."""
    return scenario.cfg.n_terms if scenario.cfg.controller == "thetad" else 1


def recording_name_of(scenario) -> str:
    """What the viewer calls the run: scenario / controller / configuration id (as
    :func:`replay.rerun_replay.recording_name` names its replay)."""
    return (f"{scenario.cfg.scenario} / {scenario.cfg.controller} / "
            f"{config_id(config_json(scenario))[:8]}")


def central_radius_of(vehicle) -> float | None:
    """The Earth's radius (km) for a truth in ECI, drawn to scale with the orbits; else None."""
    if vehicle.truth_frame == "ECI":
        from fsw.orbital import RE_KM

        return RE_KM
    return None


def units_of(vehicle, plant) -> dict[str, dict[str, str]]:
    """The units of a vehicle's truth state, the commands and the flight-model state."""
    return {"truth_state": dict(zip(vehicle.truth_names, vehicle.truth_units)),
            "control": dict(zip(plant.control_names, plant.control_units)),
            "state": dict(zip(plant.state_names, plant.state_units))}


def rows_of(ctx) -> RunRows:
    """The rows of a single-vehicle run's recording, live or saved (its replay from the log
    builds the same, :func:`replay.rerun_replay.log_rows`); with the estimator's group when the
    flight software runs one here."""
    vehicle, plant = ctx.vehicles[0], ctx.scenario.plant
    nav = ctx.plan.navigation
    names = (estimate_names(plant.state_names, plant.control_names, nav)
             if nav is not None and vehicle.name in ctx.estimates else ())
    return RunRows(plant, vehicle.truth_names, units_of(vehicle, plant), terms_shown(ctx.scenario),
                   vehicle.goal_limits, central_radius_of(vehicle), names)


def estimate_of(rows: RunRows, ctx, k: int):
    """Cycle ``k``'s (x̂, P, innovation) for the rows, or None (no estimator group, or no
    estimate yet)."""
    if not rows.shows_estimate:
        return None
    estimates = ctx.estimates[ctx.vehicles[0].name]
    if k >= len(estimates):
        return None
    e = estimates[k]
    return e.x, e.P, e.innovation


class RrdObserver:
    """Collects one row per cycle and writes the file at the end. A multi-vehicle run's
    recording is made from its MCAP log (one entity per vehicle, as ``thetad replay`` makes it),
    so it needs the ``mcap`` output too."""

    @staticmethod
    def check(cfg: Mapping[str, Any], ctx) -> None:
        if ctx.multi_vehicle and "mcap" not in ctx.outputs:
            raise ConfigError("--rrd with --no-log: a consensus run's recording is made from its "
                              "MCAP log; drop --no-log")

    def __init__(self, cfg: Mapping[str, Any], ctx) -> None:
        self.path = Path(cfg["path"])
        self.ctx = ctx
        self.rows_of = rows_of(ctx)
        self.layout = self.rows_of.layout
        self.cycles: list[int] = []
        self.t_ns: list[int] = []
        self.rows: list[np.ndarray] = []
        self.guards: list[str] = []
        self.step_events: list[str] = []
        self.events: list[tuple[int, int, str, str]] = []
        self.every: int | None = None

    def on_cycle(self, k: int, t_ns: int, cycle: Sequence[VehicleCycle]) -> None:
        if self.ctx.multi_vehicle:
            return
        c = cycle[0]
        self.cycles.append(k)
        self.t_ns.append(t_ns)
        step = c.record.step
        self.rows.append(self.rows_of.row(c.truth_state, c.command.u, c.record.step_ns,
                                          c.x_measured, t_ns * 1e-9, step.term_norms,
                                          step.contributions,
                                          estimate_of(self.rows_of, self.ctx, k)))
        self.guards.append(step.guard)
        self.step_events.append(c.record.event)

    def on_event(self, k: int, t_ns: int, kind: str, detail: str, vehicle: Vehicle = None) -> None:
        self.events.append((int(k), int(t_ns), "INFO" if kind == "mode" else "WARN",
                            f"{kind}: {detail}"))

    def finish(self, run: LoopRun, outcomes: Mapping[Vehicle, dict]) -> dict[str, Any]:
        if self.ctx.multi_vehicle:
            from replay.log_reader import read_log
            from replay.rerun_replay import replay_to_rrd

            replay_to_rrd(read_log(Path(self.ctx.outputs["mcap"]["path"])), self.path)
        elif self.rows:                        # a run that ended before its first cycle: no file
            events = sorted(self.events + cycle_events(self.cycles, self.t_ns, self.guards,
                                                       self.step_events))
            self.every = write_rrd(self.path, self.layout, np.asarray(self.cycles, dtype=np.int64),
                      np.asarray(self.t_ns, dtype=np.int64), np.vstack(self.rows),
                      recording_id=config_id(config_json(self.ctx.scenario)), events=events,
                      name=recording_name_of(self.ctx.scenario))
        return {"rrd": {"path": str(self.path), "every": self.every}} if self.every else {}

    def close(self) -> None:
        pass

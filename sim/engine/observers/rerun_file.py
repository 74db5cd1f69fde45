"""A Rerun recording (.rrd) of the run with its default blueprint (:func:`telemetry.rerun_sink.
write_rrd`), in the layout of a live stream and of ``thetad replay``."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from config.assembly import config_id, config_json
from fsw.errors import ConfigError
from sim.engine.loop import LoopRun, Vehicle, VehicleCycle
from telemetry.rerun_layout import layout_for, model_names_of, row_of
from telemetry.rerun_sink import write_rrd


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
        plant = ctx.scenario.plant
        truth_names = ctx.vehicles[0].truth_names
        model = model_names_of(plant.state_names, truth_names)
        self.n_model = len(model)
        self.layout = layout_for(truth_names, plant.control_names, model)
        self.cycles: list[int] = []
        self.t_ns: list[int] = []
        self.rows: list[np.ndarray] = []

    def on_cycle(self, k: int, t_ns: int, cycle: Sequence[VehicleCycle]) -> None:
        if self.ctx.multi_vehicle:
            return
        c = cycle[0]
        self.cycles.append(k)
        self.t_ns.append(t_ns)
        self.rows.append(row_of(c.truth_state, c.command.u, c.record.step_ns, c.x_measured,
                                self.n_model))

    def on_event(self, k: int, t_ns: int, kind: str, detail: str, vehicle: Vehicle = None) -> None:
        pass

    def finish(self, run: LoopRun, outcomes: Mapping[Vehicle, dict]) -> dict[str, Any]:
        if self.ctx.multi_vehicle:
            from replay.log_reader import read_log
            from replay.rerun_replay import replay_to_rrd

            replay_to_rrd(read_log(Path(self.ctx.outputs["mcap"]["path"])), self.path)
        elif self.rows:                        # a run that ended before its first cycle: no file
            write_rrd(self.path, self.layout, np.asarray(self.cycles, dtype=np.int64),
                      np.asarray(self.t_ns, dtype=np.int64), np.vstack(self.rows),
                      recording_id=config_id(config_json(self.ctx.scenario)))
        return {}

    def close(self) -> None:
        pass

"""The MCAP log of every cycle of every vehicle (:mod:`telemetry.mcap_sink`)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping, Sequence

from config.assembly import run_metadata
from config.scenario import epoch_ns
from fsw.errors import ConfigError
from sim.engine.loop import LoopRun, Vehicle, VehicleCycle
from sim.engine.mcap_publisher import CyclePublisher
from telemetry.mcap_sink import McapSink
from telemetry.messages import EVENT


class McapObserver:
    """Writes the run metadata, the gain table (attachment), then every cycle: truth state,
    sensor frame, command, terms, timing and cost per vehicle (messages carry ``vehicle`` in
    multi-vehicle runs), events as they happen, and the outcomes at the end."""

    @staticmethod
    def check(cfg: Mapping[str, Any], ctx) -> None:
        flush = cfg.get("flush_every", 100)
        if isinstance(flush, bool) or not isinstance(flush, int) or flush < 1:
            raise ConfigError(f"--flush-every {flush}: expected an integer >= 1")

    def __init__(self, cfg: Mapping[str, Any], ctx) -> None:
        self.path = Path(cfg["path"])
        metadata = run_metadata(ctx.scenario, ctx.table)
        plant = ctx.scenario.plant
        metadata["run"]["truth_path"] = ctx.truth_path
        metadata["run"]["units"] = json.dumps({                # for plots and readers
            "truth_state": dict(zip(ctx.vehicles[0].truth_names, ctx.vehicles[0].truth_units)),
            "control": dict(zip(plant.control_names, plant.control_units)),
            "state": dict(zip(plant.state_names, plant.state_units))})
        if ctx.vehicles[0].goal_limits:
            metadata["run"]["goal_limits"] = json.dumps(ctx.vehicles[0].goal_limits)
        self.sink = McapSink(self.path, metadata, cfg.get("flush_every", 100),
                             epoch_ns(ctx.scenario.cfg.log_epoch))
        self._closed = False
        self.sink.attach("gains.npz", ctx.gains_path.read_bytes())
        plant = ctx.scenario.plant
        measured = tuple(getattr(plant, "measurement_names", None) or plant.state_names)
        self.publishers = {
            v.name: CyclePublisher(self.sink, plant.state_names, v.truth_names, measured,
                                   plant.control_names, v.truth_frame, ctx.budget_ns, v.name)
            for v in ctx.vehicles}

    def on_cycle(self, k: int, t_ns: int, cycle: Sequence[VehicleCycle]) -> None:
        for c in cycle:
            pub = self.publishers[c.name]
            if c.command is None:
                pub.observed(k, t_ns, c.truth_state, c.frame)
            else:
                pub.cycle(k, t_ns, c.truth_state, c.frame, c.command, c.u_applied, c.record,
                          c.truth.state_cost, c.truth.control_cost)

    def on_event(self, k: int, t_ns: int, kind: str, detail: str, vehicle: Vehicle = None) -> None:
        if vehicle is None:                  # the run's event, not one vehicle's
            self.sink.publish(EVENT, k, t_ns, {"kind": kind, "detail": detail})
        else:
            self.publishers[vehicle].event(k, t_ns, kind, detail)

    def finish(self, run: LoopRun, outcomes: Mapping[Vehicle, dict]) -> dict[str, Any]:
        for vehicle, outcome in outcomes.items():
            self.publishers[vehicle].outcome(run.cycles, run.cycles * run.period_ns, outcome)
        self.close()
        return {"path": str(self.path), "messages": self.sink.messages,
                "bytes": self.path.stat().st_size}

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.sink.close()

"""Every ``every``-th cycle streamed live to a running Rerun viewer (:class:`telemetry.rerun_sink.
LiveStream`: a background sender with a bounded queue; rows it cannot take are dropped and
counted, never waited for)."""

from __future__ import annotations

from typing import Any, Mapping, Sequence

from config.assembly import config_id, config_json
from fsw.errors import ConfigError
from sim.engine.loop import LoopRun, Vehicle, VehicleCycle
from sim.engine.observers.rerun_file import (central_radius_of, recording_name_of, terms_shown,
                                             units_of)
from telemetry.rerun_layout import (display_parts, layout_for, model_names_of, relative_unit_of,
                                    row_of)
from telemetry.rerun_sink import LiveStream


class RerunLiveObserver:
    """Streams the one vehicle's rows with the layout of a saved recording."""

    @staticmethod
    def check(cfg: Mapping[str, Any], ctx) -> None:
        every = cfg.get("every", 1)
        if isinstance(every, bool) or not isinstance(every, int) or every < 1:
            raise ConfigError(f"rerun decimation {every}: expected an integer >= 1")
        if ctx.multi_vehicle:
            raise ConfigError("--rerun-connect: consensus runs are not streamed live; use --rrd, "
                              "or 'thetad replay LOG --rerun-connect URL' after the run")

    def __init__(self, cfg: Mapping[str, Any], ctx) -> None:
        plant = ctx.scenario.plant
        truth_names = ctx.vehicles[0].truth_names
        self.n_model = len(model_names_of(plant.state_names, truth_names))
        self.n_terms = terms_shown(ctx.scenario)
        self.plant = plant
        self.relative = relative_unit_of(plant) if self.n_model else None
        self.live = LiveStream(cfg["url"], layout_for(truth_names, plant.control_names,
                                                      model_names_of(plant.state_names,
                                                                     truth_names),
                                                      units_of(ctx.vehicles[0], plant),
                                                      self.n_terms, self.relative,
                                                      ctx.vehicles[0].goal_limits,
                                                      central_radius=central_radius_of(
                                                          ctx.vehicles[0])),
                               every=cfg.get("every", 1),
                               recording_id=config_id(config_json(ctx.scenario)),
                               name=recording_name_of(ctx.scenario))
        self._stats: dict | None = None

    def on_cycle(self, k: int, t_ns: int, cycle: Sequence[VehicleCycle]) -> None:
        if k % self.live.every:              # decimated: counted, and no row is built for it
            self.live.offer(k, t_ns, None)
            return
        c = cycle[0]
        step = c.record.step
        terms = (step.term_norms, step.contributions) if self.n_terms > 1 else (None, None)
        model, relative = display_parts(self.plant, c.x_measured, t_ns * 1e-9, self.relative)
        self.live.offer(k, t_ns, row_of(c.truth_state, c.command.u, c.record.step_ns,
                                        model, self.n_model, *terms, relative))

    def on_event(self, k: int, t_ns: int, kind: str, detail: str, vehicle: Vehicle = None) -> None:
        pass

    def finish(self, run: LoopRun, outcomes: Mapping[Vehicle, dict]) -> dict[str, Any]:
        self.close()
        return {"rerun_live": self._stats}

    def close(self) -> None:
        if self._stats is None:
            self._stats = self.live.close()

"""Every ``every``-th cycle streamed live to a running Rerun viewer (:class:`telemetry.rerun_sink.
LiveStream`: a background sender with a bounded queue; rows it cannot take are dropped and
counted, never waited for)."""

from __future__ import annotations

from typing import Any, Mapping, Sequence

from config.assembly import config_id, config_json
from fsw.errors import ConfigError
from sim.engine.loop import LoopRun, Vehicle, VehicleCycle
from sim.engine.observers.rerun_file import estimate_of, recording_name_of, rows_of
from telemetry.rerun_layout import CycleEvents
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
        self.ctx = ctx
        self.rows_of = rows_of(ctx)
        self.live = LiveStream(cfg["url"], self.rows_of.layout, every=cfg.get("every", 1),
                               recording_id=config_id(config_json(ctx.scenario)),
                               name=recording_name_of(ctx.scenario))
        self._stats: dict | None = None
        #: the guard changes and unusual steps as they happen (the recording's events)
        self._cycle_events = CycleEvents()

    def on_cycle(self, k: int, t_ns: int, cycle: Sequence[VehicleCycle]) -> None:
        c = cycle[0]
        record = c.record                    # the events of every cycle, decimated or not
        for event in self._cycle_events.of(k, t_ns, record.step.guard, record.event):
            self.live.event(*event)
        if k % self.live.every:              # decimated: counted, and no row is built for it
            self.live.offer(k, t_ns, None)
            return
        step = record.step
        self.live.offer(k, t_ns, self.rows_of.row(c.truth_state, c.command.u, record.step_ns,
                                                  c.x_measured, t_ns * 1e-9, step.term_norms,
                                                  step.contributions,
                                                  estimate_of(self.rows_of, self.ctx, k)))

    def on_event(self, k: int, t_ns: int, kind: str, detail: str, vehicle: Vehicle = None) -> None:
        """The flight software's events (budget, modes) and faults, as the recording's."""
        self.live.event(k, t_ns, "INFO" if kind == "mode" else "WARN", f"{kind}: {detail}")

    def finish(self, run: LoopRun, outcomes: Mapping[Vehicle, dict]) -> dict[str, Any]:
        self.close()
        return {"rerun_live": self._stats}

    def close(self) -> None:
        if self._stats is None:
            self._stats = self.live.close()

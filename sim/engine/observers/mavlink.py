"""Every command framed as MAVLink 2 HIL_ACTUATOR_CONTROLS, into a .tlog or to a UDP peer
(:mod:`telemetry.mavlink_commands`; non-blocking, drops counted)."""

from __future__ import annotations

from typing import Any, Mapping, Sequence

from fsw.errors import ConfigError
from sim.engine.loop import LoopRun, Vehicle, VehicleCycle
from telemetry.mavlink_commands import CommandFramer, parse_output


class MavlinkObserver:
    """Frames the one controlled vehicle's command each cycle."""

    @staticmethod
    def check(cfg: Mapping[str, Any], ctx) -> None:
        if ctx.multi_vehicle:
            raise ConfigError("--mavlink: a multi-vehicle (consensus) run's commands are not "
                              "framed; its MCAP log has every follower's")
        try:
            parse_output(cfg["target"])
        except ValueError as exc:
            raise ConfigError(str(exc)) from None

    def __init__(self, cfg: Mapping[str, Any], ctx) -> None:
        self.target = cfg["target"]
        try:
            self.framer = CommandFramer.open(self.target,
                                             lockstep=ctx.scenario.cfg.pacing == "lockstep")
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        self._closed = False

    def on_cycle(self, k: int, t_ns: int, cycle: Sequence[VehicleCycle]) -> None:
        for c in cycle:
            if c.command is not None:
                self.framer.command(t_ns, c.command.u)

    def on_event(self, k: int, t_ns: int, kind: str, detail: str, vehicle: Vehicle = None) -> None:
        pass

    def finish(self, run: LoopRun, outcomes: Mapping[Vehicle, dict]) -> dict[str, Any]:
        self.close()
        return {"mavlink": {"target": self.target, "frames": self.framer.frames,
                            "dropped": self.framer.dropped}}

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.framer.close()

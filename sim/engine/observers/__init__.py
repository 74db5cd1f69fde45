"""Observers: the sinks a run's cycles are handed to (:class:`sim.engine.loop.Observer`).

Each observer is one file here and one line in :data:`OBSERVERS` (or, from outside,
:func:`register_observer`). A run's ``outputs`` name the
observers to attach and their settings, e.g. ``{"mcap": {"path": "run.mcap", "flush_every":
100}, "rrd": {"path": "run.rrd"}}``. Every observer's :meth:`check` runs before the first one
opens a file, socket or thread, so bad settings leave nothing half-written behind.

| key | observer | settings |
|---|---|---|
| ``mcap`` | :class:`~sim.engine.observers.mcap.McapObserver` | ``path``, ``flush_every``, ``writer`` |
| ``rrd`` | :class:`~sim.engine.observers.rerun_file.RrdObserver` | ``path`` |
| ``rerun_live`` | :class:`~sim.engine.observers.rerun_live.RerunLiveObserver` | ``url``, ``every`` |
| ``mavlink`` | :class:`~sim.engine.observers.mavlink.MavlinkObserver` | ``target`` |
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from config.plan import RunPlan
from config.scenario import Scenario
from fsw.errors import ConfigError
from fsw.gains.table import GainTable
from sim.engine.loop import Observer, Vehicle, VehicleModels


@dataclass(frozen=True)
class VehicleInfo:
    """What an observer knows of one vehicle before the run."""

    name: Vehicle
    controlled: bool
    truth_names: tuple[str, ...]
    truth_frame: str
    truth_units: tuple[str, ...] = ()
    #: the truth's goal for displays (the RLV's touchdown bands), or None
    goal_limits: Mapping[str, Any] | None = None


@dataclass(frozen=True)
class RunContext:
    """What an observer is opened with."""

    plan: RunPlan
    table: GainTable
    gains_path: Path
    vehicles: tuple[VehicleInfo, ...]
    outputs: Mapping[str, Mapping[str, Any]]
    #: Which path integrates the truth ("numba" or "numpy"; the log's run metadata says it).
    truth_path: str = "numpy"
    #: Which tick the flight software runs ("numba": the executive's compiled tick, "numpy";
    #: "" where it runs in another process); the log's run metadata says it.
    tick_path: str = ""
    #: each controlled vehicle's cycle log (its executive's ``records``) where the flight
    #: software runs in this process; empty otherwise
    records: Mapping[Any, Any] = field(default_factory=dict)
    #: each estimating vehicle's estimates (its flight software's ``estimates`` list, one a
    #: cycle as the run goes) where the flight software runs in this process; empty otherwise
    estimates: Mapping[Any, Any] = field(default_factory=dict)

    @property
    def scenario(self) -> Scenario:
        """The scenario the run's plan was resolved from (its keys, for the log)."""
        return self.plan.scenario

    @property
    def budget_ns(self) -> int:
        """The control step's budget per cycle, ns."""
        return self.plan.clock.budget_ns

    @property
    def multi_vehicle(self) -> bool:
        return len(self.vehicles) > 1

    @classmethod
    def of(cls, plan: RunPlan, table: GainTable, gains_path, vehicles: list[VehicleModels],
           outputs: Mapping[str, Mapping[str, Any]],
           tick_path: str = "", records: Mapping[Any, Any] | None = None,
           estimates: Mapping[Any, Any] | None = None) -> "RunContext":
        info = tuple(VehicleInfo(v.name, v.actuator is not None, tuple(v.truth.state_names),
                                 getattr(v.truth, "frame", "plant"),
                                 tuple(getattr(v.truth, "state_units", ())),
                                 getattr(v.truth, "goal_limits", None)) for v in vehicles)
        return cls(plan, table, Path(gains_path), info, outputs,
                   getattr(vehicles[0].truth, "path", "numpy"), tick_path, dict(records or {}),
                   dict(estimates or {}))


#: Observer keys -> class ("module:Class", imported on first use), in the order observers are
#: opened and finished: the MCAP log first (a multi-vehicle .rrd is made from it).
OBSERVERS: dict[str, str | type] = {
    "mcap": "sim.engine.observers.mcap:McapObserver",
    "mavlink": "sim.engine.observers.mavlink:MavlinkObserver",
    "rerun_live": "sim.engine.observers.rerun_live:RerunLiveObserver",
    "rrd": "sim.engine.observers.rerun_file:RrdObserver",
}


def register_observer(key: str, cls: str | type) -> None:
    """Attach another kind of observer under ``key`` (finished after the built-in ones)."""
    if key in OBSERVERS:
        raise ValueError(f"observer '{key}' is registered already")
    OBSERVERS[key] = cls


def _observer_class(key: str) -> type:
    cls = OBSERVERS[key]
    if isinstance(cls, str):
        import importlib

        module, _, name = cls.partition(":")
        cls = OBSERVERS[key] = getattr(importlib.import_module(module), name)
    return cls


def prepare_observers(outputs: Mapping[str, Mapping[str, Any]], plan: RunPlan) -> None:
    """Before the gain-table design: let each requested observer start what takes long to start
    (its optional ``prepare(cfg, plan)``: the MCAP log's writer process), unknown keys
    skipped (:func:`build_observers` refuses them)."""
    for key in OBSERVERS:
        if key in outputs:
            prepare = getattr(_observer_class(key), "prepare", None)
            if prepare is not None:
                prepare(outputs[key], plan)


def build_observers(ctx: RunContext) -> list[Observer]:
    """Check every requested observer's settings, then open them in :data:`OBSERVERS` order.

    Raises
    ------
    ConfigError
        An unknown output key or bad settings (nothing has been opened then).
    """
    unknown = sorted(set(ctx.outputs) - set(OBSERVERS))
    if unknown:
        raise ConfigError(f"outputs: unknown {unknown}; known: {list(OBSERVERS)}")
    chosen = [(key, _observer_class(key)) for key in OBSERVERS if key in ctx.outputs]
    for key, cls in chosen:
        cls.check(ctx.outputs[key], ctx)
    opened: list[Observer] = []
    try:
        for key, cls in chosen:
            opened.append(cls(ctx.outputs[key], ctx))
    except BaseException:
        for obs in opened:
            obs.close()
        raise
    return opened

"""The MCAP log of every cycle of every vehicle (:mod:`telemetry.log_writer`: by default written
by a log-writer process on the other core, ``writer = "inline"`` in this thread)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Mapping, Sequence

from config.assembly import run_metadata
from config.scenario import epoch_ns
from fsw.errors import ConfigError
from fsw.estimation.base import estimate_names
from sim.engine.loop import LoopRun, Vehicle, VehicleCycle
from sim.engine.log_rows import ColumnWindow, cycle_row
from telemetry.cycle_rows import VehicleNames
from telemetry.log_writer import WRITERS, LogSpec, open_log, prestart_writer
from telemetry.run_end import ending


#: ``writer = "auto"`` hands the log to a writer process still starting from this many rows
#: (cycles × vehicles): a shorter run does not win back a new process's start-up on the other
#: core. A writer whose start is paid (started before the design and ready by the loop, or one
#: that has written a log of this process already) is taken for any run.
PROCESS_FROM_ROWS = 2000


def writer_for(cfg: Mapping[str, Any], plan) -> str:
    """Who writes the log: ``process`` or ``inline`` (``auto``: the process when a writer whose
    start is paid waits, else by the run's rows, its cycles × vehicles if it runs to its end)."""
    writer = cfg.get("writer", "auto")
    if writer != "auto":
        return writer
    from telemetry.log_writer import SUPPORTED, writer_waiting

    if not SUPPORTED:
        return "inline"
    if writer_waiting():
        return "process"
    rows = plan.clock.cycles * len(plan.vehicles)
    return "process" if rows >= PROCESS_FROM_ROWS else "inline"


class McapObserver:
    """Writes the run metadata, the gain table (attachment), then every cycle: truth state,
    sensor frame, command, terms, timing and cost per vehicle (messages carry ``vehicle`` in
    multi-vehicle runs), events as they happen, and the outcomes at the end."""

    @staticmethod
    def prepare(cfg: Mapping[str, Any], plan) -> None:
        """Start the writer process now, when it may write this run's log (``process``, or
        ``auto``): its interpreter starts on the other core while the gain table is designed
        and the flight software boots, and ``auto`` takes it for a short run too when it is
        ready by then (the J2 default run's loop is then shorter than with the inline writer)."""
        if cfg.get("writer", "auto") in ("auto", "process"):
            prestart_writer()

    @staticmethod
    def check(cfg: Mapping[str, Any], ctx) -> None:
        flush = cfg.get("flush_every", 100)
        if isinstance(flush, bool) or not isinstance(flush, int) or flush < 1:
            raise ConfigError(f"--flush-every {flush}: expected an integer >= 1")
        writer = cfg.get("writer", "auto")
        if writer not in ("auto", *WRITERS):
            raise ConfigError(f"--log-writer {writer!r}: expected one of auto, "
                              f"{', '.join(WRITERS)}")

    def __init__(self, cfg: Mapping[str, Any], ctx) -> None:
        self.path = Path(cfg["path"])
        metadata = run_metadata(ctx.scenario, ctx.table)
        plant = ctx.scenario.plant
        metadata["run"]["truth_path"] = ctx.truth_path
        if ctx.tick_path:
            metadata["run"]["tick_path"] = ctx.tick_path
        metadata["run"]["units"] = json.dumps({                # for plots and readers
            "truth_state": dict(zip(ctx.vehicles[0].truth_names, ctx.vehicles[0].truth_units)),
            "control": dict(zip(plant.control_names, plant.control_units)),
            "state": dict(zip(plant.state_names, plant.state_units))})
        if ctx.vehicles[0].goal_limits:
            metadata["run"]["goal_limits"] = json.dumps(ctx.vehicles[0].goal_limits)
        measured = plant.measured_names()
        nav = ctx.plan.navigation
        estimated = (() if nav is None else
                     estimate_names(plant.state_names, plant.control_names, nav))
        # absolute paths: the writer process may have started in another working directory
        spec = LogSpec(os.path.abspath(self.path), metadata, cfg.get("flush_every", 100),
                       epoch_ns(ctx.scenario.cfg.log_epoch),
                       (("gains.npz", os.path.abspath(ctx.gains_path)),),
                       tuple(VehicleNames(v.name, tuple(v.truth_names), measured,
                                          tuple(plant.control_names), v.truth_frame, ctx.budget_ns,
                                          estimated)
                             for v in ctx.vehicles))
        self.writer = writer_for(cfg, ctx.plan)
        self.log = open_log(spec, self.writer)
        self._closed = False
        #: how the run ended, when it stopped early (None: it did not say, the log is cut)
        self._ending: dict | None = None
        # the log-writer process takes the cycles as windows of the run's own columns where
        # the flight software keeps its records in this process (every controlled vehicle's)
        # (from the loop's start on, when it hands over its tracks: until then, rows)
        controlled = [v.name for v in ctx.vehicles if v.controlled]
        self._window = (ColumnWindow(ctx.records, self.log.hand_over_every,
                                     ctx.plan.clock.cycles)
                        if self.writer == "process" and controlled
                        and all(name in ctx.records for name in controlled) else None)
        self._columns: ColumnWindow | None = None
        #: each estimating vehicle's estimates (its flight software's list; empty: none)
        self._estimates = dict(ctx.estimates)

    def start(self, tracks) -> None:
        if self._window is not None:
            self._window.start(tracks)
            self._columns = self._window

    def on_cycle(self, k: int, t_ns: int, cycle: Sequence[VehicleCycle]) -> None:
        if self._estimates:
            self._write_estimates(k, t_ns)
        columns = self._columns
        if columns is not None:
            columns.added = k + 1            # the window's cycles so far, and at its last cycle
            if k >= columns.cut_at:          # it goes over (tested here: no call a cycle)
                self.log.columns(columns.take())
            return
        for c in cycle:
            self.log.row(cycle_row(k, t_ns, c))

    def _write_estimates(self, k: int, t_ns: int) -> None:
        """Cycle ``k``'s estimate of every estimating vehicle (``/fsw/estimate``)."""
        for vehicle, estimates in self._estimates.items():
            if k < len(estimates):
                e = estimates[k]
                self.log.estimate(vehicle, k, t_ns, e.x.tolist(), e.P.tolist(),
                                  e.innovation.tolist(), e.updated)

    def _hand_over_columns(self) -> None:
        """The cycles kept in the window so far, handed over (before an event or the end)."""
        if self._columns is not None and self._columns.pending:
            self.log.columns(self._columns.take())

    def on_event(self, k: int, t_ns: int, kind: str, detail: str, vehicle: Vehicle = None) -> None:
        self._hand_over_columns()                 # the cycles before it come before it
        self.log.event(vehicle, k, t_ns, kind, detail)

    def settle(self) -> None:
        self._hand_over_columns()
        self.log.settle()

    def finish(self, run: LoopRun, outcomes: Mapping[Vehicle, dict]) -> dict[str, Any]:
        self._hand_over_columns()
        for vehicle, outcome in outcomes.items():
            self.log.outcome(vehicle, run.cycles, run.cycles * run.period_ns, outcome)
        self._closed = True
        # the path as the user gave it (the writer process was handed an absolute one)
        return {**self.log.close(ending("completed")), "path": str(self.path),
                "writer": self.writer}

    def on_stop(self, record: dict) -> None:
        """The run stopped early (:func:`telemetry.run_end.ending_of`): the log ends with it."""
        self._ending = record

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            try:                         # a run that stopped early: its last cycles too
                self._hand_over_columns()
            finally:
                self.log.close(self._ending)

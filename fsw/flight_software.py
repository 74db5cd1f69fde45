"""The flight-software step: a sensor frame in, an actuator command out, with per-cycle records.

The flight software boots from a gain-table file (:meth:`FlightSoftware.boot`), looks the gain
cycle up from the frame time, runs the selected law, and measures the control step's own time
(``perf_counter_ns`` around the law alone). Input it cannot use (an invalid frame, a non-finite
state) and a non-finite command both hold the last command and are reported in the record.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np

from fsw.gains import table as gain_table
from fsw.gains.table import GainTable
from fsw.interfaces import ActuatorCommand, SensorFrame
from fsw.laws.base import StepResult
from fsw.laws.factory import make_law
from fsw.laws.thetad import ThetaDSettings
from fsw.plant import Plant

EVENT_NONE = "none"
EVENT_INVALID_INPUT = "invalid_input"        # frame flagged invalid or state not finite
EVENT_NONFINITE_COMMAND = "nonfinite_command"  # the law returned NaN/inf


@dataclass(frozen=True)
class CycleRecord:
    """What one flight cycle did (telemetry).

    Attributes
    ----------
    cycle : int
        Cycle number (0-based).
    gain_cycle : int
        Gain-table row used.
    step : StepResult
        The law's output (command, per-term contributions, guard code).
    step_ns : int
        Measured control-step time, nanoseconds (the law alone).
    event : str
        ``EVENT_*`` code of what the flight software did about bad input or output.
    """

    cycle: int
    gain_cycle: int
    step: StepResult
    step_ns: int
    event: str


class FlightSoftware:
    """One flight-software instance running one control law over one gain table."""

    def __init__(self, plant: Plant, table: GainTable, controller: str,
                 settings: ThetaDSettings) -> None:
        self.plant = plant
        self.table = table
        self.controller = controller
        self.law = make_law(controller, plant, table, settings)
        self._warm_up()
        self._cycle = 0
        self._last_u = np.zeros(plant.m)

    def _warm_up(self) -> None:
        """One throw-away step at boot, so that the first flight cycle pays no compilation or
        first-call cost; the law is reset afterwards."""
        x = np.asarray(self.plant.defaults.get("x0", np.ones(self.plant.n)), dtype=float)
        self.law.step(0, x if x.shape == (self.plant.n,) else np.ones(self.plant.n))
        self.law.reset()

    @classmethod
    def boot(cls, plant: Plant, table_path: str | os.PathLike[str], controller: str,
             settings: ThetaDSettings, expected_hash: str | None = None) -> "FlightSoftware":
        """Load the gain table from ``table_path`` (hash-checked) and build the flight software."""
        return cls(plant, gain_table.load(table_path, expected_hash), controller, settings)

    def gain_cycle(self, t_ns: int) -> int:
        """Gain-table row for time ``t_ns``: floor(t / dt), clamped to the last cycle."""
        return min(max(int(t_ns) // self.table.dt_ns, 0), self.table.cycles - 1)

    def on_sensor(self, frame: SensorFrame) -> tuple[ActuatorCommand, CycleRecord]:
        """Run one cycle on ``frame``; return the command and the cycle's record."""
        k = self.gain_cycle(frame.t_ns)
        x = frame.x
        if not frame.valid or not np.all(np.isfinite(x)):
            step = _hold(self._last_u, self.law.n_terms)
            record = CycleRecord(self._cycle, k, step, 0, EVENT_INVALID_INPUT)
        else:
            t_start = time.perf_counter_ns()
            step = self.law.step(k, x)
            step_ns = time.perf_counter_ns() - t_start
            event = EVENT_NONE
            if not np.all(np.isfinite(step.u)):
                step = _hold(self._last_u, self.law.n_terms)
                event = EVENT_NONFINITE_COMMAND
            record = CycleRecord(self._cycle, k, step, step_ns, event)
        self._last_u = step.u
        command = ActuatorCommand(frame.t_ns, step.u, self._cycle)
        self._cycle += 1
        return command, record


def _hold(u: np.ndarray, n_terms: int) -> StepResult:
    contributions = np.zeros((n_terms, u.shape[0]))
    return StepResult(u.copy(), contributions, 0, np.zeros(n_terms), "held_last_command")

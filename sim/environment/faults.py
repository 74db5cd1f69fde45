"""Fault injection from the scenario's ``[[faults]]`` tables.

Each fault is a table with ``kind`` and, for the windowed kinds, ``start_s`` (default 0) and
``end_s`` (default: the end of the run), simulated seconds; the window is [start, end).

| kind | entries | effect on the cycles in the window |
|---|---|---|
| ``sensor_dropout`` | | frames arrive flagged invalid |
| ``sensor_bias`` | ``bias`` (number or one per measured value) | the bias is added to the frame |
| ``sensor_nan`` | | the frame's values are NaN |
| ``sensor_stale`` | | the frame of the window's first cycle is delivered again (same time stamp and values) |
| ``actuator_stuck`` | | the actuator holds the output it had when the window opened |
| ``actuator_lost`` | | the actuator outputs zero |
| ``cpu_overload`` | ``extra_us`` (> 0) | the control step is made that much longer (a busy wait inside the measured step) |
| ``kill`` | ``at_cycle`` | the process sends itself SIGKILL after that cycle (the crash test) |

In consensus runs a windowed fault hits one follower: ``vehicle`` (default: the first).

The harness applies the sensor faults to the frame the sensor model made, the actuator faults
to the actuator model's output, and logs a ``fault`` event when each window opens and closes.
"""

from __future__ import annotations

import math
import os
import signal
from dataclasses import dataclass
from typing import Any

import numpy as np

from fsw.errors import ConfigError
from fsw.interfaces import SensorFrame

WINDOWED = ("sensor_dropout", "sensor_bias", "sensor_nan", "sensor_stale", "actuator_stuck",
            "actuator_lost", "cpu_overload")
FAULT_KINDS = WINDOWED + ("kill",)
_EXTRA = {"sensor_bias": {"bias"}, "cpu_overload": {"extra_us"}, "kill": {"at_cycle"}}
_VEHICLE = {"vehicle"}         # multi-vehicle runs: which follower (default: the first)


@dataclass
class Fault:
    """One windowed fault: kind, window [start_ns, end_ns), parameters, cycles it touched."""

    kind: str
    start_ns: int
    end_ns: int
    bias: Any = 0.0
    extra_ns: int = 0
    cycles: int = 0
    held: Any = None          # sensor_stale: the frame; actuator_stuck: the output
    vehicle: str | None = None

    def active(self, t_ns: int) -> bool:
        return self.start_ns <= t_ns < self.end_ns

    def summary(self) -> dict[str, Any]:
        out = {"kind": self.kind, "start_s": self.start_ns / 1e9,
               "end_s": None if self.end_ns >= 2**62 else self.end_ns / 1e9,
               "cycles_affected": self.cycles}
        if self.kind == "sensor_bias":
            out["bias"] = self.bias
        if self.kind == "cpu_overload":
            out["extra_us"] = self.extra_ns / 1e3
        if self.vehicle is not None:
            out["vehicle"] = self.vehicle
        return out


#: Longest busy wait a cpu_overload fault adds to a step, µs (one second).
MAX_EXTRA_US = 1e6
#: Latest fault window bound accepted, s (no end_s: to the end of the run).
MAX_FAULT_S = 1e8


def _seconds(fault: dict[str, Any], i: int, key: str, default: float) -> float:
    value = fault.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value) \
            or value < 0 or (value > MAX_FAULT_S and value != default):
        raise ConfigError(f"key 'faults[{i}].{key}': {value!r}, expected seconds from 0 to "
                          f"{MAX_FAULT_S:g}")
    return float(value)


class FaultPlan:
    """The faults of a run, applied by the harness each cycle."""

    def __init__(self, faults: list[dict[str, Any]], n_measured: int | None = None,
                 vehicles: list[str] | None = None) -> None:
        self.kill_at: int | None = None
        self.vehicles = vehicles
        self.faults: list[Fault] = []
        if not isinstance(faults, list):
            raise ConfigError(f"key 'faults': {faults!r}, expected a list of tables")
        for i, fault in enumerate(faults):
            if not isinstance(fault, dict):
                raise ConfigError(f"key 'faults[{i}]': {fault!r}, expected a table")
            kind = fault.get("kind")
            if kind not in FAULT_KINDS:
                raise ConfigError(f"key 'faults[{i}].kind': {kind!r}, expected one of "
                                  f"{list(FAULT_KINDS)}")
            allowed = {"kind"} | _EXTRA.get(kind, set()) | (
                {"start_s", "end_s"} if kind in WINDOWED else set()) | (
                _VEHICLE if vehicles and kind in WINDOWED else set())
            unknown = sorted(set(fault) - allowed)
            if unknown:
                raise ConfigError(f"key 'faults[{i}]' ({kind}): unknown entries {unknown}; "
                                  f"known: {sorted(allowed)}")
            if kind == "kill":
                at = fault.get("at_cycle")
                if isinstance(at, bool) or not isinstance(at, int) or at < 0:
                    raise ConfigError(f"key 'faults[{i}].at_cycle': {at!r}, expected an integer >= 0")
                self.kill_at = at
                continue
            start = _seconds(fault, i, "start_s", 0.0)
            end = _seconds(fault, i, "end_s", math.inf)
            if not end > start:
                raise ConfigError(f"key 'faults[{i}]': end_s = {end} is not after start_s = {start}")
            f = Fault(kind, round(start * 1e9), 2**62 if math.isinf(end) else round(end * 1e9))
            if vehicles:
                f.vehicle = fault.get("vehicle", vehicles[0])
                if f.vehicle not in vehicles:
                    raise ConfigError(f"key 'faults[{i}].vehicle': {f.vehicle!r}, expected one "
                                      f"of the followers {vehicles}")
            if kind == "sensor_bias":
                f.bias = self._bias(fault, i, n_measured)
            if kind == "cpu_overload":
                extra = fault.get("extra_us")
                if isinstance(extra, bool) or not isinstance(extra, (int, float)) \
                        or not 0 < extra <= MAX_EXTRA_US:
                    raise ConfigError(f"key 'faults[{i}].extra_us': {extra!r}, expected a "
                                      f"positive number of µs up to {MAX_EXTRA_US:g} (a busy "
                                      f"wait each cycle: 1e12 µs would run for ever)")
                f.extra_ns = round(extra * 1e3)
            self.faults.append(f)
        self._was_active = [False] * len(self.faults)
        self.events: list[tuple[int, int, str]] = []

    @staticmethod
    def _bias(fault: dict[str, Any], i: int, n: int | None):
        if "bias" not in fault:
            raise ConfigError(f"key 'faults[{i}].bias' is required for sensor_bias")
        bias = fault["bias"]
        try:
            arr = np.asarray(bias, dtype=float)
        except (TypeError, ValueError):
            raise ConfigError(f"key 'faults[{i}].bias': {bias!r}, expected a number or a list "
                              f"of numbers") from None
        if arr.ndim > 1 or (arr.ndim == 1 and n is not None and arr.shape[0] != n) \
                or not np.all(np.isfinite(arr)):
            raise ConfigError(f"key 'faults[{i}].bias': {bias!r}, expected a finite number or "
                              f"{n} finite numbers (one per measured value)")
        return bias

    def transitions(self, cycle: int, t_ns: int) -> list[str]:
        """``"kind start"`` / ``"kind end"`` for every window that opens or closes at this cycle
        (``kind@vehicle`` in multi-vehicle runs); each is also kept in :attr:`events` as
        (cycle, t_ns, detail)."""
        out = []
        for j, f in enumerate(self.faults):
            now = f.active(t_ns)
            if now != self._was_active[j]:
                name = f.kind if f.vehicle is None else f"{f.kind}@{f.vehicle}"
                out.append(f"{name} {'start' if now else 'end'}")
                self._was_active[j] = now
        self.events += [(cycle, t_ns, detail) for detail in out]
        return out

    def changes_frames(self, vehicle: str | None = None) -> bool:
        """Whether a sensor fault of the plan may change ``vehicle``'s frames."""
        return any(f.kind.startswith("sensor_") and f.vehicle == vehicle for f in self.faults)

    def sensor(self, frame: SensorFrame, vehicle: str | None = None) -> SensorFrame:
        """The frame (of ``vehicle``, in multi-vehicle runs) after the active sensor faults."""
        for f in self.faults:
            if not f.kind.startswith("sensor_") or not f.active(frame.t_ns) or f.vehicle != vehicle:
                continue
            f.cycles += 1
            if f.kind == "sensor_dropout":
                frame = SensorFrame(frame.t_ns, frame.x, False, frame.schedule)
            elif f.kind == "sensor_bias":
                frame = SensorFrame(frame.t_ns, frame.x + np.asarray(f.bias, dtype=float),
                                    frame.valid, frame.schedule)
            elif f.kind == "sensor_nan":
                frame = SensorFrame(frame.t_ns, np.full_like(frame.x, np.nan), frame.valid,
                                    frame.schedule)
            elif f.kind == "sensor_stale":
                if f.held is None:
                    f.held = frame
                frame = f.held
        return frame

    def actuator(self, t_ns: int, u: np.ndarray, u_before: np.ndarray,
                 vehicle: str | None = None) -> np.ndarray:
        """The actuator output after the active actuator faults (``u_before``: last cycle's)."""
        for f in self.faults:
            if not f.kind.startswith("actuator_") or not f.active(t_ns) or f.vehicle != vehicle:
                continue
            f.cycles += 1
            if f.kind == "actuator_lost":
                u = np.zeros_like(u)
            else:
                if f.held is None:
                    f.held = np.array(u_before, dtype=float)
                u = f.held.copy()
        return u

    def load_ns(self, t_ns: int, vehicle: str | None = None) -> int:
        """Busy time to add to this cycle's control step (``cpu_overload``), ns."""
        total = 0
        for f in self.faults:
            if f.kind == "cpu_overload" and f.active(t_ns) and f.vehicle == vehicle:
                f.cycles += 1
                total += f.extra_ns
        return total

    def summary(self) -> list[dict[str, Any]]:
        """Each windowed fault with the cycles it touched (for the run summary)."""
        return [f.summary() for f in self.faults]

    def after_cycle(self, k: int) -> None:
        """Apply what is due after cycle ``k``."""
        if self.kill_at is not None and k == self.kill_at:
            os.kill(os.getpid(), signal.SIGKILL)

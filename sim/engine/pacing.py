"""Pacing: how the engine's simulated time relates to the wall clock.

* ``fast``: no waiting; as fast as possible; deterministic (same inputs, same bits).
* ``realtime``: cycle k starts at wall time start + k·dt/accel. The engine sleeps until shortly
  before that instant and spins for the rest (sleep alone overshoots the instant). Lateness,
  the start's delay past its scheduled instant, is measured every cycle; a cycle is *late* when
  its lateness exceeds ``late_fraction`` of the (accelerated) period. Like Basilisk's clock
  synchronisation, a late loop does not try to catch up by skipping: it runs every cycle, late.
* ``lockstep``: no wall-clock pacing; the truth waits for each command (sim/engine/links.py).
"""

from __future__ import annotations

import time

import numpy as np

from fsw.errors import ConfigError

from config.scenario import PACING_MODES

#: Sleep until this long before the target instant, then spin (ns).
SPIN_NS = 300_000


class Pacer:
    """Paces cycles to the wall clock (``realtime``) or not at all.

    Parameters
    ----------
    mode : str
        One of :data:`PACING_MODES`.
    period_ns : int
        Flight cycle period, simulated ns.
    accel : float
        Simulated seconds per wall-clock second (realtime only; > 0).
    late_fraction : float
        Lateness, as a fraction of the wall period, above which a cycle counts as late.
    cycles : int
        Number of cycles (to preallocate the lateness record).
    """

    def __init__(self, mode: str, period_ns: int, accel: float = 1.0, late_fraction: float = 0.1,
                 cycles: int = 0) -> None:
        if mode not in PACING_MODES:
            raise ConfigError(f"--pacing {mode!r}: expected one of {list(PACING_MODES)}")
        if not (isinstance(accel, (int, float)) and accel > 0 and np.isfinite(accel)):
            raise ConfigError(f"key 'accel': expected a positive number, got {accel!r}")
        self.mode = mode
        self.wall_period_ns = period_ns / float(accel)
        self.late_threshold_ns = late_fraction * self.wall_period_ns
        self.lateness_ns = np.zeros(cycles, dtype=np.int64)
        self._start_ns = 0

    def start(self) -> None:
        """Mark the wall-clock origin (call right before cycle 0)."""
        self._start_ns = time.perf_counter_ns()

    def wait(self, k: int) -> int:
        """Block until cycle ``k``'s wall instant (realtime); return its lateness in ns (≥ 0)."""
        if self.mode != "realtime":
            return 0
        target = self._start_ns + int(round(k * self.wall_period_ns))
        now = time.perf_counter_ns()
        if target - now > SPIN_NS:
            time.sleep((target - now - SPIN_NS) * 1e-9)
        while (now := time.perf_counter_ns()) < target:
            pass
        late = now - target
        if k < self.lateness_ns.shape[0]:
            self.lateness_ns[k] = late
        return late

    def stats(self, cycles: int | None = None) -> dict[str, float | int]:
        """``late_cycles`` and ``jitter_p99_us`` (99th percentile of start lateness, µs) over the
        first ``cycles`` cycles (default: all)."""
        lat = self.lateness_ns[:cycles]
        if self.mode != "realtime" or lat.size == 0:
            return {}
        return {"late_cycles": int(np.count_nonzero(lat > self.late_threshold_ns)),
                "jitter_p99_us": float(np.percentile(lat, 99) / 1e3),
                "lateness_max_us": float(lat.max() / 1e3)}

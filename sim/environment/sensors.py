"""Sensor models: how the truth state becomes the frame the flight software sees.

:class:`SensorModel` (ideal by default) applies, in order: a delay of ``delay_cycles`` cycles (the
frame carries the truth state of k cycles earlier; no frame is valid before k states exist), a
constant ``bias`` and seeded white Gaussian noise of standard deviation ``noise_std`` (both per
state, state units), and dropout with probability ``dropout`` per frame (the frame is flagged
invalid). Noise and dropout draw from one seeded PCG64 generator: same seed, same frames.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from fsw.errors import ConfigError
from fsw.interfaces import SensorFrame

SENSOR_KEYS = ("noise_std", "bias", "delay_cycles", "dropout", "seed")


def _per_state(value: Any, n: int, key: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ConfigError(f"key 'sensor.{key}': expected a number or {n} finite numbers, got {value!r}")
    return arr


class SensorModel:
    """A full-state sensor with delay, bias, noise and dropout.

    Parameters
    ----------
    n : int
        Number of states.
    noise_std, bias : float or (n,) array
        State units; default 0.
    delay_cycles : int
        Whole flight cycles of delay (≥ 0).
    dropout : float
        Probability in [0, 1) that a frame is flagged invalid.
    seed : int
        Seed of the noise and dropout generator.
    """

    def __init__(self, n: int, noise_std: Any = 0.0, bias: Any = 0.0, delay_cycles: int = 0,
                 dropout: float = 0.0, seed: int = 0) -> None:
        self.noise_std = _per_state(noise_std, n, "noise_std")
        if np.any(self.noise_std < 0):
            raise ConfigError(f"key 'sensor.noise_std': negative entry in {self.noise_std.tolist()}")
        self.bias = _per_state(bias, n, "bias")
        if isinstance(delay_cycles, bool) or not isinstance(delay_cycles, int) or delay_cycles < 0:
            raise ConfigError(f"key 'sensor.delay_cycles': expected an integer >= 0, got {delay_cycles!r}")
        if not (isinstance(dropout, (int, float)) and 0.0 <= dropout < 1.0):
            raise ConfigError(f"key 'sensor.dropout': expected a probability in [0, 1), got {dropout!r}")
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
            raise ConfigError(f"key 'sensor.seed': expected an integer from 0 to 2**63 - 1, "
                              f"got {seed!r}")
        self.delay_cycles = delay_cycles
        self.dropout = float(dropout)
        self._rng = np.random.Generator(np.random.PCG64(seed))
        self._history: deque[tuple[np.ndarray, float | None]] = deque(maxlen=delay_cycles + 1)
        self._noisy = bool(np.any(self.noise_std > 0))

    @classmethod
    def from_config(cls, n: int, table: dict[str, Any]) -> "SensorModel":
        """Build from a scenario's ``sensor`` table (keys :data:`SENSOR_KEYS`)."""
        unknown = sorted(set(table) - set(SENSOR_KEYS))
        if unknown:
            raise ConfigError(f"key 'sensor': unknown entries {unknown}; known: {list(SENSOR_KEYS)}")
        return cls(n, **table)

    @property
    def pure(self) -> bool:
        """Whether each frame is a function of its own measurement alone (no delay, noise or
        dropout): its values ``x + bias``, valid, with the schedule value as measured; then
        :meth:`values_of` remakes a run's frames' values from its measurements, to the bit."""
        return not (self.delay_cycles or self._noisy or self.dropout > 0.0)

    def values_of(self, x_true: np.ndarray) -> np.ndarray:
        """The values of the frames a :attr:`pure` sensor makes of the measurements ``x_true``
        (rows, state units): the same sum :meth:`measure` takes, entry by entry."""
        return x_true + self.bias

    def measure(self, t_ns: int, x_true: np.ndarray, schedule: float | None = None) -> SensorFrame:
        """The frame delivered at ``t_ns`` (ns) for the true flight-model state ``x_true`` and
        gain-schedule value ``schedule`` (delayed together; no noise on the schedule value)."""
        if self.delay_cycles:
            self._history.append((np.array(x_true, dtype=float), schedule))
            valid = len(self._history) > self.delay_cycles
            x_old, schedule = self._history[0]
            x = x_old + self.bias
        else:                                   # no delay: this state (the sum is a new array)
            valid = True
            x = np.asarray(x_true, dtype=float) + self.bias
        if self._noisy:
            x = x + self.noise_std * self._rng.standard_normal(x.shape[0])
        if self.dropout > 0.0 and self._rng.random() < self.dropout:
            valid = False
        return SensorFrame(t_ns=int(t_ns), x=x, valid=valid, schedule=schedule)

"""Actuator models: how a command becomes the input the truth integrates.

:class:`ActuatorModel` holds each command over the cycle (zero-order hold), clips it to
±``saturation`` (control units) and limits its change to ``rate_limit`` (control units per second)
times the cycle period, then adds its ``bias`` (control units: an offset of the actuator's
output the flight software is not told about, an unknown input disturbance). Defaults are ideal
(no limits, no bias).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fsw.errors import ConfigError

ACTUATOR_KEYS = ("saturation", "rate_limit", "bias")


def _limit(value: Any, m: int, key: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(m, float(arr))
    if arr.shape != (m,) or np.any(np.isnan(arr)) or np.any(arr <= 0):
        raise ConfigError(f"key 'actuator.{key}': expected a positive number or {m} positive "
                          f"numbers, got {value!r}")
    return arr


def _bias(value: Any, m: int) -> np.ndarray:
    try:
        arr = np.broadcast_to(np.asarray(value, dtype=float), (m,)).copy()
    except (TypeError, ValueError):
        arr = None
    if arr is None or not np.all(np.isfinite(arr)):
        raise ConfigError(f"key 'actuator.bias': expected a finite number or {m} finite numbers, "
                          f"got {value!r}")
    return arr


class ActuatorModel:
    """Zero-order hold with optional saturation and rate limit, per control.

    Parameters
    ----------
    m : int
        Number of controls.
    saturation, rate_limit : float or (m,) array, optional
        Magnitude limit (control units) and slew-rate limit (control units per second).
    bias : float or (m,) array, optional
        Added to the limited input (control units; the truth integrates it, the flight software
        does not know it).
    """

    def __init__(self, m: int, saturation: Any = None, rate_limit: Any = None,
                 bias: Any = None) -> None:
        self.saturation = None if saturation is None else _limit(saturation, m, "saturation")
        self.rate_limit = None if rate_limit is None else _limit(rate_limit, m, "rate_limit")
        self.bias = None if bias is None else _bias(bias, m)
        self._last = np.zeros(m)
        self._started = False

    @classmethod
    def from_config(cls, m: int, table: dict[str, Any]) -> "ActuatorModel":
        """Build from a scenario's ``actuator`` table (keys :data:`ACTUATOR_KEYS`)."""
        unknown = sorted(set(table) - set(ACTUATOR_KEYS))
        if unknown:
            raise ConfigError(f"key 'actuator': unknown entries {unknown}; known: {list(ACTUATOR_KEYS)}")
        return cls(m, **table)

    def apply(self, u_cmd: np.ndarray, dt_ns: int) -> np.ndarray:
        """The input held over the next ``dt_ns`` nanoseconds for the command ``u_cmd``."""
        u = np.array(u_cmd, dtype=float)
        if self.saturation is not None:
            u = np.clip(u, -self.saturation, self.saturation)
        if self.rate_limit is not None and self._started:
            step = self.rate_limit * (dt_ns * 1e-9)
            u = self._last + np.clip(u - self._last, -step, step)
        self._last = u
        self._started = True
        return u if self.bias is None else u + self.bias

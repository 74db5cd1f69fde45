"""Sensor models: how the truth state becomes the frame the flight software sees."""

from __future__ import annotations

import numpy as np

from fsw.interfaces import SensorFrame


class IdealSensor:
    """Measures the full state exactly, every cycle, always valid."""

    def measure(self, t_ns: int, x_true: np.ndarray) -> SensorFrame:
        """The frame at ``t_ns`` (ns) for the truth state ``x_true`` (copied)."""
        return SensorFrame(t_ns=int(t_ns), x=np.array(x_true, dtype=float), valid=True)

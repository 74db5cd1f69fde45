"""The classical fourth-order Runge–Kutta step, for the flight side's own predictions (design
time: the sampled reference model, a plant's context along the gain rows, the D-term
prediction). The truth simulator has its own integrators (sim/truth/integrators.py)."""

from __future__ import annotations

from typing import Callable

import numpy as np


def rk4_step(rate: Callable[[float, np.ndarray], np.ndarray], t: float, y: np.ndarray,
             h: float) -> np.ndarray:
    """y(t + h) for y' = rate(t, y): one classical RK4 step (t and h in the rate's unit)."""
    k1 = rate(t, y)
    k2 = rate(t + 0.5 * h, y + 0.5 * h * k1)
    k3 = rate(t + 0.5 * h, y + 0.5 * h * k2)
    k4 = rate(t + h, y + h * k3)
    return y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

"""A delayed sensor's frames: the estimate carried from the measurement's time to the frame's.

A sensor of latency d cycles (``navigation.delay_cycles``) delivers at cycle k the state of
cycle k − d. The filter runs at the measurement's time (it predicts to it with the command that
was applied then and updates there); the law needs the state now, so the estimate is carried
forward over the d intervals since, with the commands issued over them (the flight software
knows them: it issued them), by the flight model (a continuous-discrete prediction: the mean by
RK4 of f(x) + B(x) u, ``substeps`` steps an interval; the covariance by the model's SDC matrix
frozen at the mean, P ← Φ P Φᵀ + Q_d, Van Loan). What the filter holds is not moved: the next
frame is fused at its own measurement time.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from fsw.estimation.kalman import transition_and_noise
from fsw.plant import Plant
from fsw.rk4 import rk4_step


def carried_forward(plant: Plant, x: np.ndarray, P: np.ndarray, W: np.ndarray,
                    commands: Sequence[np.ndarray], intervals: Sequence[float],
                    substeps: int) -> tuple[np.ndarray, np.ndarray]:
    """(x̂, P) after each interval of ``intervals`` (the independent variable's) with its
    command of ``commands`` held (module docstring)."""
    for u, h in zip(commands, intervals):
        if not h > 0:
            continue
        u = np.asarray(u, dtype=float)
        phi, q_d = transition_and_noise(np.asarray(plant.A(x), dtype=float), W, h)
        dh = h / substeps

        def rate(_s, y, u=u):
            return plant.f(y) + plant.B(y) @ u

        for i in range(substeps):
            x = rk4_step(rate, i * dh, x, dh)
        P = phi @ P @ phi.T + q_d
        P = 0.5 * (P + P.T)
    return x, P

"""A plant with a constant input disturbance as more states: what an estimator estimates when
the flight software is not told of a disturbance (the seed's open problem 2; docs/estimation.md).

With d (m, control units) entering as the command does, ẋ = f(x) + B(x)(u + d), ḋ = 0 (+ w_d):
the augmented state z = [x; d] has

    f̃(z) = [f(x) + B(x) d; 0],   Ã(z) = [[A(x), B(x)], [0, 0]],   B̃(z) = [B(x); 0],

an SDC form (Ã(z) z = f̃(z)) with the split [[A0, g0], [0, 0]]. Every estimator of this package
runs on it unchanged; the flight software flies its law on x̂ and subtracts d̂ from the command
when ``navigation.disturbance.feedforward`` is set (the seed's model-known disturbance, as the
J2 application feeds its reference's forward).
"""

from __future__ import annotations

import numpy as np


class InputDisturbed:
    """``plant`` with its m inputs' constant disturbance appended to its state (module
    docstring): ``f``, ``A``, ``B`` of z = [x; d]."""

    def __init__(self, plant) -> None:
        self.plant = plant
        self.n, self.m = plant.n + plant.m, plant.m
        self.name = f"{plant.name}+d"
        self.schedule = plant.schedule

    def f(self, z: np.ndarray) -> np.ndarray:
        n = self.plant.n
        x, d = z[:n], z[n:]
        out = np.zeros(self.n)
        out[:n] = self.plant.f(x) + self.plant.B(x) @ d
        return out

    def A(self, z: np.ndarray) -> np.ndarray:
        n = self.plant.n
        x = z[:n]
        out = np.zeros((self.n, self.n))
        out[:n, :n] = self.plant.A(x)
        out[:n, n:] = self.plant.B(x)
        return out

    def B(self, z: np.ndarray) -> np.ndarray:
        n = self.plant.n
        out = np.zeros((self.n, self.m))
        out[:n] = self.plant.B(z[:n])
        return out


def augmented_split(a0: np.ndarray, g0: np.ndarray) -> np.ndarray:
    """[[A0, g0], [0, 0]]: the augmented plant's constant split."""
    n, m = g0.shape
    out = np.zeros((n + m, n + m))
    out[:n, :n], out[:n, n:] = a0, g0
    return out

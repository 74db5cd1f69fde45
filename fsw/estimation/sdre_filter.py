"""The recursive SDRE filter: the covariance carried from frame to frame with the plant's SDC
matrices frozen at the estimate over each interval (the SDRE filter of the literature; the
finite-horizon dual of the FSDRE law, which would re-solve the recursion from the start at every
frame, is not this: docs/estimation.md).

Continuous-discrete: over each interval the model is frozen at the last estimate x̂⁺, ẋ =
A(x̂⁺) x + B(x̂⁺) u, and both the mean and the covariance are propagated with its exact
zero-order-hold transition (Φ, Γ, Q_d: :func:`fsw.estimation.kalman.discretized`); each usable
frame updates both. On a linear plant (A, B constant) this is the continuous-discrete Kalman
filter exactly (tests/test_estimation.py).
"""

from __future__ import annotations

import numpy as np

from fsw.estimation.base import Estimate, NavigationSettings
from fsw.estimation.kalman import discretized, predicted_covariance, updated
from fsw.plant import Plant


class SdreFilter:
    """The SDRE filter of ``plant`` with ``settings``."""

    name = "sdre"

    def __init__(self, plant: Plant, settings: NavigationSettings) -> None:
        self.plant, self.settings = plant, settings
        self._no_innovation = np.full(settings.H.shape[0], np.nan)
        self.reset()

    def reset(self) -> None:
        self._x = np.array(self.settings.x0, dtype=float)
        self._P = np.array(self.settings.P0, dtype=float)
        self._s: float | None = None

    def step(self, y: np.ndarray | None, s: float, u_prev: np.ndarray) -> Estimate:
        cfg = self.settings
        if self._s is not None and s != self._s:
            x = self._x
            phi, gamma, q_d = discretized(self.plant.A(x), self.plant.B(x), cfg.W, s - self._s)
            self._x = phi @ x + gamma @ np.asarray(u_prev, dtype=float)
            self._P = predicted_covariance(self._P, phi, q_d)
        self._s = s
        if y is None:
            return Estimate(self._x.copy(), self._P.copy(), self._no_innovation, False)
        self._x, self._P, innovation = updated(self._x, self._P, np.asarray(y, dtype=float),
                                               cfg.H, cfg.V)
        return Estimate(self._x.copy(), self._P.copy(), innovation, True)

"""The extended Kalman filter: the baseline the θ-D filter is measured against.

Continuous-discrete (docs/estimation.md): between frames the mean follows the nonlinear model
ẋ = f(x) + B(x) u (classical RK4, ``substeps`` steps over the interval, the command held) and
the covariance the model linearized at the last estimate, F = ∂(f(x) + B(x)u)/∂x, discretized
with Van Loan's process noise (:func:`fsw.estimation.kalman.discretized`); each usable frame
updates both (:func:`fsw.estimation.kalman.updated`).

F is a central finite difference: column i from x ± δ_i e_i with δ_i = 1e-6 · max(|x_i|, 1)
(state units). On a linear plant it is F to rounding, and the filter is the linear Kalman
filter up to the RK4 propagation of the mean (tests/test_estimation.py holds both).
"""

from __future__ import annotations

import numpy as np

from fsw.estimation.base import Estimate, NavigationSettings
from fsw.estimation.kalman import discretized, predicted_covariance, updated
from fsw.plant import Plant

#: the relative step of the finite-difference Jacobian (module docstring)
JACOBIAN_STEP = 1e-6


class ExtendedKalman:
    """The EKF of ``plant`` with ``settings`` (:class:`~fsw.estimation.base.NavigationSettings`)."""

    name = "ekf"

    def __init__(self, plant: Plant, settings: NavigationSettings) -> None:
        self.plant, self.settings = plant, settings
        self._no_innovation = np.full(settings.H.shape[0], np.nan)
        self.reset()

    def reset(self) -> None:
        self._x = np.array(self.settings.x0, dtype=float)
        self._P = np.array(self.settings.P0, dtype=float)
        self._s: float | None = None

    def _rate(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """ẋ = f(x) + B(x) u (per unit of the independent variable)."""
        return self.plant.f(x) + self.plant.B(x) @ u

    def jacobian(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """F = ∂(f(x) + B(x)u)/∂x at ``x``, (n, n), by central differences."""
        n = x.shape[0]
        out = np.empty((n, n))
        for i in range(n):
            delta = JACOBIAN_STEP * max(abs(x[i]), 1.0)
            up, down = x.copy(), x.copy()
            up[i] += delta
            down[i] -= delta
            out[:, i] = (self._rate(up, u) - self._rate(down, u)) / (2.0 * delta)
        return out

    def _propagated(self, x: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
        """The mean after ``h`` (RK4, ``substeps`` equal steps, ``u`` held)."""
        steps = self.settings.substeps
        dh = h / steps
        for _ in range(steps):
            k1 = self._rate(x, u)
            k2 = self._rate(x + 0.5 * dh * k1, u)
            k3 = self._rate(x + 0.5 * dh * k2, u)
            k4 = self._rate(x + dh * k3, u)
            x = x + (dh / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return x

    def step(self, y: np.ndarray | None, s: float, u_prev: np.ndarray) -> Estimate:
        cfg = self.settings
        u = np.asarray(u_prev, dtype=float)
        if self._s is not None and s != self._s:
            h = s - self._s
            F = self.jacobian(self._x, u)
            phi, _, q_d = discretized(F, self.plant.B(self._x), cfg.W, h)
            self._x = self._propagated(self._x, u, h)
            self._P = predicted_covariance(self._P, phi, q_d)
        self._s = s
        if y is None:
            return Estimate(self._x.copy(), self._P.copy(), self._no_innovation, False)
        self._x, self._P, innovation = updated(self._x, self._P, np.asarray(y, dtype=float),
                                               cfg.H, cfg.V)
        return Estimate(self._x.copy(), self._P.copy(), innovation, True)

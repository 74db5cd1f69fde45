"""The extended Kalman filter: the baseline the θ-D filter is measured against.

Continuous-discrete (docs/estimation.md): between frames the mean follows the nonlinear model
ẋ = f(x) + B(x) u (classical RK4, ``substeps`` steps over the interval, the command held) and
the covariance the model linearized at the last estimate, F = ∂(f(x) + B(x)u)/∂x, discretized
with Van Loan's process noise (:func:`fsw.estimation.kalman.transition_and_noise`); each usable frame
updates both (:func:`fsw.estimation.kalman.updated`).

F is a central finite difference: column i from x ± δ_i e_i with δ_i = 1e-6 · max(|x_i|, 1)
(state units). On a linear plant it is F to rounding, and the filter is the linear Kalman
filter up to the RK4 propagation of the mean (tests/test_estimation.py holds both).
"""

from __future__ import annotations

import numpy as np

from fsw.estimation.base import NavigationSettings
from fsw.estimation.kalman import (ContinuousDiscreteFilter, predicted_covariance,
                                   transition_and_noise)
from fsw.plant import Plant

#: the relative step of the finite-difference Jacobian (module docstring)
JACOBIAN_STEP = 1e-6


class ExtendedKalman(ContinuousDiscreteFilter):
    """The EKF of ``plant`` with ``settings`` (:class:`~fsw.estimation.base.NavigationSettings`)."""

    name = "ekf"

    def __init__(self, plant: Plant, settings: NavigationSettings) -> None:
        self.plant = plant
        super().__init__(settings)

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

    def _mean_after(self, x: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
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

    def propagated(self, x, P, u, h):
        """The mean by the nonlinear model, the covariance by its linearization at ``x``."""
        phi, q_d = transition_and_noise(self.jacobian(x, u), self.settings.W, h)
        return self._mean_after(x, u, h), predicted_covariance(P, phi, q_d)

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

from fsw.estimation.base import NavigationSettings
from fsw.estimation.kalman import ContinuousDiscreteFilter, discretized, predicted_covariance
from fsw.plant import Plant


class SdreFilter(ContinuousDiscreteFilter):
    """The recursive SDRE filter of ``plant`` with ``settings``."""

    name = "sdre"

    def __init__(self, plant: Plant, settings: NavigationSettings) -> None:
        self.plant = plant
        super().__init__(settings)

    def propagated(self, x, P, u, h):
        """Mean and covariance by the zero-order hold of the model frozen at ``x``."""
        phi, gamma, q_d = discretized(self.plant.A(x), self.plant.B(x), self.settings.W, h)
        return phi @ x + gamma @ u, predicted_covariance(P, phi, q_d)

"""The finite-horizon SDRE filter (``estimator = "fsdre"``): the dual of the FSDRE law, the
θ-D filter's reference (docs/estimation.md).

At the frame after the j-th interval (length h), the model frozen at the last estimate x̂⁺
(F = A(x̂⁺), sampled over h: Φ, Q_d by Van Loan, Γ by the hold), the mean is propagated by the
hold, x̂⁻ = Φ x̂⁺ + Γ u, and the a-priori covariance is the filter recursion re-solved from the
start for the frozen model: j steps of P⁻_{i+1} = Φ P⁻_i Φᵀ + Q_d − Φ P⁻_i Hᵀ (V + H P⁻_i Hᵀ)⁻¹
H P⁻_i Φᵀ from P⁻_0 = P0, in closed form (:func:`fsw.gains.discrete_riccati.frozen_discrete_riccati`
on the dual: Φ → Φᵀ, Γ → Hᵀ, M_d → 0, R_d → V, S_f → P0: a discrete algebraic Riccati solve a
frame), or by the j steps themselves when the frozen pair has no stabilizing solution (a cost
that grows with the run). Then a usable frame updates both. For a linear plant at its nominal
interval it is the continuous-discrete Kalman filter.
"""

from __future__ import annotations

import numpy as np

from fsw.estimation.base import NavigationSettings
from fsw.estimation.kalman import ContinuousDiscreteFilter, transition_and_noise
from fsw.estimation.thetad_filter import frozen_hold
from fsw.gains.discrete_riccati import frozen_discrete_riccati, riccati_step
from fsw.plant import Plant


class FsdreFilter(ContinuousDiscreteFilter):
    """The finite-horizon SDRE filter of ``plant`` with ``settings``."""

    name = "fsdre"

    def __init__(self, plant: Plant, settings: NavigationSettings) -> None:
        self.plant = plant
        n, p = settings.H.shape[1], settings.H.shape[0]
        self._no_cross = np.zeros((n, p))
        super().__init__(settings)

    def reset(self) -> None:
        super().reset()
        self._steps = 0

    def propagated(self, x, P, u, h):
        """The mean by the frozen model's hold; the covariance re-solved from P0 (``P`` is not
        carried)."""
        st = self.settings
        phi, gamma = frozen_hold(self.plant, x, h)
        _, q_d = transition_and_noise(self.plant.A(x), st.W, h)
        self._steps += 1
        dual = (phi.T, st.H.T, q_d, self._no_cross, st.V)
        try:
            p = frozen_discrete_riccati(*dual, st.P0, self._steps)
        except (np.linalg.LinAlgError, ValueError):
            p = 0.5 * (st.P0 + st.P0.T)
            for _ in range(self._steps):
                p = riccati_step(p, *dual)[0]
        return phi @ x + gamma @ u, 0.5 * (p + p.T)

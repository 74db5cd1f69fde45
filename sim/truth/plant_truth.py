"""Truth for plants without a separate truth model: the plant's own ẋ = f(x) + B(x) u.

Integrated by classical RK4 with ``substeps`` fixed steps per flight cycle, the command held
constant (zero-order hold) over the cycle. The running cost ½ xᵀ Q x and ½ uᵀ R u are integrated
alongside as two extra states, with the same steps, so J is exact to the integrator's order.
Accuracy on the 2-D benchmark at 1 ms cycles and 4 substeps: ~1e-12 against DOP853 at
rtol 1e-13 (tests/test_truth.py).
"""

from __future__ import annotations

import numpy as np

from fsw.plant import Plant
from sim.integrators import rk4_step


class PlantTruth:
    """Truth state of one plant, propagated cycle by cycle.

    Parameters
    ----------
    plant : Plant
        Provides f(x) and B(x).
    x0 : (n,) array
        Initial state, state units.
    substeps : int
        RK4 steps per flight cycle (≥ 1).
    q, r : arrays (n, n), (m, m)
        Weights of the running cost.
    """

    def __init__(self, plant: Plant, x0: np.ndarray, substeps: int, q: np.ndarray,
                 r: np.ndarray) -> None:
        self.plant = plant
        self.substeps = int(substeps)
        self._q = q
        self._r = r
        n = plant.n
        self._y = np.zeros(n + 2)
        self._y[:n] = x0
        self._n = n

    @property
    def x(self) -> np.ndarray:
        """Current truth state (copy), state units."""
        return self._y[: self._n].copy()

    @property
    def state_cost(self) -> float:
        """½ ∫ xᵀ Q x dt so far."""
        return float(self._y[self._n])

    @property
    def control_cost(self) -> float:
        """½ ∫ uᵀ R u dt so far."""
        return float(self._y[self._n + 1])

    def propagate(self, u: np.ndarray, dt_ns: int) -> None:
        """Advance by one flight cycle of ``dt_ns`` nanoseconds with the command ``u`` held."""
        n = self._n
        plant = self.plant
        q, half_uru = self._q, 0.5 * float(u @ self._r @ u)

        def deriv(y: np.ndarray) -> np.ndarray:
            x = y[:n]
            out = np.empty(n + 2)
            out[:n] = plant.f(x) + plant.B(x) @ u
            out[n] = 0.5 * float(x @ q @ x)
            out[n + 1] = half_uru
            return out

        h = dt_ns * 1e-9 / self.substeps
        y = self._y
        for _ in range(self.substeps):
            y = rk4_step(deriv, y, h)
        self._y = y

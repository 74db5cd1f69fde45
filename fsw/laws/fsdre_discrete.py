"""The discrete finite-horizon SDRE baseline over a ``form = "discrete"`` gain table.

At every cycle k it freezes A = A(x), B = B(x), samples plant and cost exactly over the step h
(zero-order hold, :mod:`fsw.gains.sampling`: Φ, Γ, Q_d, M_d, R_d) and solves the frozen
finite-horizon discrete Riccati problem with N − k − 1 steps left after this one in closed form
(:func:`fsw.gains.discrete_riccati.frozen_discrete_riccati`): P = P_{k+1} of the frozen problem,
u = −(R_d + ΓᵀPΓ)⁻¹(ΓᵀPΦ + M_dᵀ) x. The same interface, grid and weights as the continuous
FSDRE; a frozen pair with no stabilizing solution holds the previous command (``solve_failed``).
"""

from __future__ import annotations

import numpy as np

from fsw.gains.discrete_riccati import frozen_discrete_riccati
from fsw.gains.sampling import sample
from fsw.gains.table import GainTable
from fsw.laws.base import GUARD_NONE, GUARD_SOLVE_FAILED, StepResult
from fsw.plant import Plant


class DiscreteFsdreLaw:
    """Discrete finite-horizon SDRE (one term). Implements :class:`fsw.laws.base.ControlLaw`."""

    name = "fsdre"
    n_terms = 1

    def __init__(self, plant: Plant, table: GainTable, settings: object = None) -> None:
        self.plant = plant
        self.table = table
        self._h = float(table.meta["sample_step"])
        self._q = table.arrays["q"]
        self._r = np.linalg.inv(table.arrays["r_inv"])
        self._s_f = table.arrays["s_f"]
        self._last_u = np.zeros(plant.m)

    def reset(self) -> None:
        self._last_u = np.zeros(self.plant.m)

    def step(self, k: int, x: np.ndarray, max_terms: int | None = None,
             feedback: np.ndarray | None = None, s_ns: int | None = None) -> StepResult:
        """Discrete FSDRE command at cycle ``k`` and state ``x`` (``max_terms`` and ``s_ns``
        are not used); the gain multiplies ``feedback`` (default ``x``)."""
        norms = np.zeros(1)
        try:
            phi, gamma, q_d, m_d, r_d = sample(self.plant.A(x), self.plant.B(x), self._q,
                                               self._r, self._h)
            left = self.table.cycles - k - 1
            p = frozen_discrete_riccati(phi, gamma, q_d, m_d, r_d, self._s_f, max(left, 0))
            pg = p @ gamma
            u = -np.linalg.solve(r_d + gamma.T @ pg,
                                 (pg.T @ phi + m_d.T) @ (x if feedback is None else feedback))
        except (np.linalg.LinAlgError, ValueError):
            u = None
        if u is None or not np.all(np.isfinite(u)):
            u = self._last_u.copy()
            return StepResult(u, u[None, :].copy(), 0, norms, GUARD_SOLVE_FAILED)
        norms[0] = np.linalg.norm(p)
        self._last_u = u
        return StepResult(u.copy(), u[None, :].copy(), 1, norms, GUARD_NONE)

"""The finite-horizon SDRE baseline (Heydari & Balakrishnan), behind the same interface.

At every cycle it freezes A = A(x), B = B(x) and solves the frozen finite-horizon Riccati problem
exactly at time-to-go τ = tf − t_k, in the inverse-free form of
:func:`fsw.gains.riccati.frozen_finite_horizon_riccati`; u = −R⁻¹ Bᵀ P x. It is implemented as
carefully as the θ-D law (same loop, same table grid and weights, no handicap): it is the
comparison the seed's tables rest on. If the frozen pair has no stabilizing ARE solution, the
step holds the previous command and reports ``solve_failed``.
"""

from __future__ import annotations

import numpy as np

from fsw.gains.riccati import frozen_finite_horizon_riccati
from fsw.gains.table import GainTable
from fsw.laws.base import GUARD_NONE, GUARD_SOLVE_FAILED, StepResult
from fsw.plant import Plant


class FsdreLaw:
    """FSDRE over a gain table's grid and weights. Implements :class:`fsw.laws.base.ControlLaw`."""

    name = "fsdre"
    n_terms = 1

    def __init__(self, plant: Plant, table: GainTable, settings: object = None) -> None:
        self.plant = plant
        self.table = table
        self._r = np.linalg.inv(table.r_inv)
        self._last_u = np.zeros(plant.m)

    def reset(self) -> None:
        self._last_u = np.zeros(self.plant.m)

    def step(self, k: int, x: np.ndarray, max_terms: int | None = None,
             feedback: np.ndarray | None = None, s_ns: int | None = None) -> StepResult:
        """FSDRE command at cycle ``k`` and state ``x`` (``max_terms`` is ignored: one term);
        the gain P(x) multiplies ``feedback`` (default ``x``). Time-to-go τ = tf − s, s the
        exact position ``s_ns`` when given, else row k's grid point."""
        tab = self.table.arrays
        at_ns = int(tab["t_ns"][k]) if s_ns is None else int(s_ns)
        tau_s = (self.table.tf_ns - at_ns) * 1e-9
        a = self.plant.A(x)
        b = self.plant.B(x)
        norms = np.zeros(1)
        try:
            p = frozen_finite_horizon_riccati(a, b, tab["q"], self._r, tab["s_f"], tau_s)
        except (np.linalg.LinAlgError, ValueError):
            p = None
        if p is None or not np.all(np.isfinite(p)):
            u = self._last_u.copy()
            return StepResult(u, u[None, :].copy(), 0, norms, GUARD_SOLVE_FAILED)
        norms[0] = np.linalg.norm(p)
        u = -(tab["r_inv"] @ (b.T @ (p @ (x if feedback is None else feedback))))
        self._last_u = u
        return StepResult(u.copy(), u[None, :].copy(), 1, norms, GUARD_NONE)

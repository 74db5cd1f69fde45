"""The discrete finite-horizon SDRE baseline over a ``form = "discrete"`` gain table.

At every cycle k it freezes A = A(x̄), B = B(x̄) (x̄ where the sample is linearized,
:mod:`fsw.laws.sample_point`: by default half a sample ahead of the measured x), samples plant
and cost exactly over the step h (zero-order hold, :mod:`fsw.gains.sampling`: Φ, Γ, Q_d, M_d,
R_d) and solves the frozen finite-horizon discrete Riccati problem with N − k − 1 steps left
after this one in closed form (:func:`fsw.gains.discrete_riccati.frozen_discrete_riccati`):
P = P_{k+1} of the frozen problem, u = −(R_d + ΓᵀPΓ)⁻¹(ΓᵀPΦ + M_dᵀ) x. The same interface, grid and weights as the continuous
FSDRE; a frozen pair with no stabilizing solution holds the previous command (``solve_failed``).
"""

from __future__ import annotations

import numpy as np

from fsw.gains.discrete_riccati import frozen_discrete_riccati, riccati_step
from fsw.gains.sampling import sample
from fsw.gains.table import GainTable
from fsw.laws.base import GUARD_NONE, GUARD_SOLVE_FAILED, StepResult
from fsw.laws.sample_point import SamplePoint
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
        # the prediction's previous command is also what a failed solve holds
        self._point = SamplePoint(plant, self._h, getattr(settings, "discrete_freeze", "midpoint"))

    def reset(self) -> None:
        self._point.reset()

    def step(self, k: int, x: np.ndarray, max_terms: int | None = None,
             feedback: np.ndarray | None = None, s_ns: int | None = None) -> StepResult:
        """Discrete FSDRE command at cycle ``k`` and state ``x`` (``max_terms`` is not used);
        the gain multiplies ``feedback`` (default ``x``). With ``s_ns`` (the frame's exact grid
        position) the horizon after this sample is counted exactly: whole samples and one short
        last one of the remaining distance (the spec's prototype's count), so the gain is
        continuous in s instead of jumping from row to row."""
        norms = np.zeros(1)
        try:
            x_bar = self._point.state(x)
            a, b = self.plant.A(x_bar), self.plant.B(x_bar)
            dt, tf = self.table.dt_ns, self.table.tf_ns
            at_ns = k * dt if s_ns is None else int(s_ns)
            this_ns = dt if s_ns is None else min(dt, max(tf - at_ns, 1))   # short at the end
            phi, gamma, q_d, m_d, r_d = sample(a, b, self._q, self._r, this_ns * 1e-9)
            left_ns = max(tf - at_ns - this_ns, 0)    # after this sample
            whole, short_ns = divmod(left_ns, dt)
            terminal = self._s_f
            if short_ns:                               # the short last sample, frozen too
                terminal, _ = riccati_step(self._s_f, *sample(a, b, self._q, self._r,
                                                              short_ns * 1e-9))
            p = frozen_discrete_riccati(phi, gamma, q_d, m_d, r_d, terminal, int(whole))
            pg = p @ gamma
            u = -np.linalg.solve(r_d + gamma.T @ pg,
                                 (pg.T @ phi + m_d.T) @ (x if feedback is None else feedback))
        except (np.linalg.LinAlgError, ValueError):
            u = None
        if u is None or not np.all(np.isfinite(u)):
            u = self._point.u_prev.copy()
            return StepResult(u, u[None, :].copy(), 0, norms, GUARD_SOLVE_FAILED)
        norms[0] = np.linalg.norm(p)
        self._point.commanded(u)
        return StepResult(u.copy(), u[None, :].copy(), 1, norms, GUARD_NONE)

"""The θ-D filter (``estimator = "thetad"``): the θ-D method on the dual of the control
problem, the seed's open problem 4 (docs/estimation.md, "The θ-D filter"; docs/method.md).

Offline, the filter table (:mod:`fsw.estimation.filter_table`): the a-priori covariance
P0⁻_j of the split F0 (the gain table's A0) a row per cycle, and each row's Stein factors.
Online, at the frame after the j-th interval (length h, the independent variable's), with the
command u held over it:

1. the mean, by the model frozen at the last estimate x̂⁺ (its exact zero-order hold over h:
   Φ = e^{F(x̂⁺) h}, Γ = ∫₀ʰ e^{F(x̂⁺) s} ds B(x̂⁺)):  x̂⁻ = Φ x̂⁺ + Γ u;
2. the covariance, by the perturbation series of the dual Riccati map around the table's row
   (the discrete θ-D law's, :func:`fsw.laws.thetad_discrete.riccati_map_series`, on the dual:
   Φ_c(θ) = Φ0ᵀ + θ ΔΦᵀ, Γ_c = Hᵀ, M_d = 0, R_d = V, with ΔΦ = (Φ − Φ0)/θ the departure of this
   interval's transition from the split's):

       P̂⁻ = P0⁻_j + Σ_{n≥1} θⁿ Pn,   Pn − Φclᵀ Pn Φcl = Cn,
       Cn = the θⁿ coefficient of F_dual(P0⁻_j + Σ_{i<n} θⁱ Pi; θ);

   the same guard as the law (``truncate``: a term whose Frobenius norm does not decrease is not
   used), T0 alone on an unusable row, and P0⁻_j alone when the sum is not positive definite;
3. the update with a usable frame: L = P̂⁻ Hᵀ (H P̂⁻ Hᵀ + V)⁻¹, x̂⁺ = x̂⁻ + L (y − H x̂⁻),
   P⁺ = (I − L H) P̂⁻ (:func:`fsw.estimation.kalman.updated`).

No covariance is carried from frame to frame: the table and the series give it anew each
cycle, as the law's gain is. For a linear plant (F(x) = F0, H constant) and the nominal interval,
ΔΦ = 0, every Pn is zero, and the filter is the continuous-discrete Kalman filter exactly
(tests/test_thetad_filter.py). Beyond the table's rows the last one (the filter's steady state,
where it converged) is held.

Two evaluations, as the laws have: ``kernel = "numpy"``, the readable reference here, and
``"numba"`` (the default), the compiled twin :mod:`fsw.estimation.thetad_filter_kernel`.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from fsw.estimation.base import NavigationSettings
from fsw.estimation.filter_table import FilterTable, design_for
from fsw.estimation.kalman import ContinuousDiscreteFilter
from fsw.gains.lyapunov import solve as stein_solve
from fsw.laws.thetad_discrete import riccati_map_series
from fsw.plant import Plant


def frozen_hold(plant: Plant, x: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(Φ, Γ): the exact zero-order hold over ``h`` of the model frozen at ``x``."""
    a, b = plant.A(x), plant.B(x)
    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = a, b
    e = sla.expm(block * h)
    return e[:n, :n], e[:n, n:]


class ThetaDFilter(ContinuousDiscreteFilter):
    """The θ-D filter of ``plant`` about the split ``split`` (F0, the gain table's A0), with
    ``settings`` (its nominal interval ``h``, its rows, its series length and guard), flying
    ``table`` (the gain table's filter table) or a table it designs."""

    name = "thetad"

    def __init__(self, plant: Plant, settings: NavigationSettings, split: np.ndarray,
                 table: FilterTable | None = None) -> None:
        self.plant = plant
        #: the filter table: the gain table's (``table``, checked by the caller to be this
        #: design's), or designed here
        self.table = design_for(split, settings) if table is None else table
        #: where the table came from: "gain table" or "designed at boot"
        self.table_source = "designed at boot" if table is None else "gain table"
        n, p = settings.H.shape[1], settings.H.shape[0]
        self._no_cross = np.zeros((n, p))
        self._zero = np.zeros((n, n))
        tab = self.table
        #: the compiled twin's row stacks (:mod:`fsw.estimation.thetad_filter_kernel`)
        self._lyap = np.ascontiguousarray(np.stack([tab.lyap_v, tab.lyap_w, tab.lyap_m], axis=1),
                                          dtype=np.complex128)
        self._p_out = np.zeros((n, n))
        self._kernel = None
        if settings.kernel == "numba":
            from fsw.estimation.thetad_filter_kernel import propagate

            self._kernel = propagate
        super().__init__(settings)
        if self._kernel is not None:            # its first call compiles or loads: at boot
            x = np.zeros(n) if settings.x0 is None else np.array(settings.x0, dtype=float)
            with np.errstate(all="ignore"):       # (a state of no meaning to the plant: zeros)
                self._propagated_numba(x, np.zeros(plant.m), self.table.h0)
            self.reset()

    def reset(self) -> None:
        super().reset()
        self._row = 0
        #: terms the last covariance used (1: the table's row alone)
        self.terms_used = 1

    def covariance(self, row: int, phi: np.ndarray) -> np.ndarray:
        """P̂⁻ at ``row`` for an interval whose transition is ``phi`` (module docstring, 2)."""
        tab, st = self.table, self.settings
        row = min(row, tab.rows - 1)
        p0 = tab.p0[row]
        self.terms_used = 1
        if st.n_terms == 1 or not tab.usable[row]:
            return p0.copy()
        phi_s = [tab.phi0.T, (phi - tab.phi0).T]
        gamma_s = [st.H.T]
        v, w, m = tab.lyap_v[row], tab.lyap_w[row], tab.lyap_m[row]
        terms, partial, norm_prev = [p0], p0.copy(), float(np.linalg.norm(p0))
        for i in range(1, st.n_terms):
            rhs = riccati_map_series(terms + [self._zero], phi_s, gamma_s, tab.q_d,
                                     self._no_cross, st.V, i)[i]
            term = stein_solve(v, w, m, 0.5 * (rhs + rhs.T))
            norm = float(np.linalg.norm(term))
            if st.guard != "off" and not norm <= norm_prev:
                break
            terms.append(term)
            partial, norm_prev = partial + term, norm
            self.terms_used = i + 1
        partial = 0.5 * (partial + partial.T)
        try:
            np.linalg.cholesky(partial)
        except np.linalg.LinAlgError:
            self.terms_used = 1
            return p0.copy()
        return partial

    def propagated(self, x, P, u, h):
        """The mean by the frozen model's hold; the covariance from the table and the series
        (``P`` is not carried). ``settings.kernel`` "numba": the compiled twin."""
        self._row += 1
        if self._kernel is not None:
            return self._propagated_numba(x, u, h)
        phi, gamma = frozen_hold(self.plant, x, h)
        return phi @ x + gamma @ u, self.covariance(self._row, phi)

    def _propagated_numba(self, x, u, h):
        tab, st = self.table, self.settings
        row = min(self._row, tab.rows - 1)
        a_x = np.ascontiguousarray(self.plant.A(x), dtype=float)
        b_x = np.ascontiguousarray(self.plant.B(x), dtype=float)
        x_next, self.terms_used = self._kernel(
            a_x, b_x, np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(u, dtype=float),
            float(h), tab.phi0, tab.q_d, st.H, st.V, tab.p0[row], bool(tab.usable[row]),
            self._lyap[row], st.n_terms, st.guard != "off", self._p_out)
        return x_next, self._p_out.copy()

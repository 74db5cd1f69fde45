"""The discrete-time θ-D law: the online step over a ``form = "discrete"`` gain table
(docs/method.md, "Discrete-time θ-D"; the seed's open problem 3).

The table holds, per cycle k, P0_k of the finite-horizon discrete Riccati recursion on the split
sampled over the interval (plant and cost: Φ0_k, Γ0_k, Q_d, M_d, R_d; constant for a constant
split, time-varying along a plant's reference model, :mod:`fsw.gains.sampled_model`), and the
factorized Stein operator S_k(P) = P − Φclᵀ P Φcl, Φcl = Φ0_k − Γ0_k K0_k. Online, at the state x
where the sample is linearized (:mod:`fsw.laws.sample_point`: by default predicted half a
sample ahead of the measured one, which the command's y stays):

    Φ(x), Γ(x) = ZOH of (A(x), B(x)) over h   (with a reference model: Φ0_k plus the frozen
                 ZOH at x less the frozen ZOH at the reference, the same for Γ),
    ΔΦ = (Φ(x) − Φ0_k)/θ,  ΔΓ = (Γ(x) − Γ0_k)/θ,
    F(P; θ) = ΦᵀPΦ + Q_d − (ΦᵀPΓ + M_d)(R_d + ΓᵀPΓ)⁻¹(ΓᵀPΦ + M_dᵀ),  Φ = Φ0 + θΔΦ, Γ = Γ0 + θΔΓ,
    P(θ) = P0_{k+1} + Σ_{n≥1} θⁿ Pn,
    Cn = the θⁿ coefficient of F(P0_{k+1} + Σ_{j<n} θʲ Pj; θ)      (Pn itself contributes
         Φclᵀ Pn Φcl at that order, the Stein operator's other half),
    Pn = S_k⁻¹(εn(t_k) · Cn),
    u  = −(R_d + Γ(x)ᵀ P̂ Γ(x))⁻¹ (Γ(x)ᵀ P̂ Φ(x) + M_dᵀ) · y,   P̂ = P0_{k+1} + Σ θⁿ Pn,

the perturbation series of the discrete Riccati equation of the sampled plant at x, with the
terms frozen over the step as the continuous law freezes its Lyapunov terms. For a plant with
constant A and B (ΔΦ = ΔΓ = 0) every Pn is zero and u is exactly finite-horizon discrete LQ on the
sampled plant and cost. The coefficients Cn are computed by truncated power-series arithmetic
(:func:`series_mul`, :func:`series_inv`): readable, and exact to rounding at every order. The
cost matrices are the split's, sampled exactly; their dependence on x over one sample is not in
the series (it enters at O(h²) of the perturbation). Term n's share of u is u⁽ⁿ⁾ − u⁽ⁿ⁻¹⁾ (the
command with the partial sums through n and n − 1), so the shares sum to u.

Two evaluations, as the continuous law has: ``kernel = "numpy"``, the readable reference here
(numpy and scipy's matrix exponential), and ``kernel = "numba"`` (default), the compiled twin
:mod:`fsw.laws.thetad_discrete_kernel`. The runtime guard, the anytime budget and the
ill-conditioned-row policies behave as the continuous law's.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from fsw.gains.discrete_riccati import riccati_step
from fsw.gains.lyapunov import solve as stein_solve
from fsw.gains.sampling import sample
from fsw.gains.table import GainTable
from fsw.laws.base import (GUARD_HELD, GUARD_NONE, GUARD_TRUNCATED, GUARD_UNUSABLE,
                           GUARD_UNUSABLE_HELD, StepResult)
from fsw.laws.sample_point import SamplePoint
from fsw.laws.thetad import GUARD_OF_CODE, ThetaDSettings, native_sdc_of
from fsw.plant import Plant


def series_mul(a: list[np.ndarray], b: list[np.ndarray], order: int) -> list[np.ndarray]:
    """Coefficients 0 … ``order`` of the product of two matrix power series in θ (missing
    coefficients are zero; a coefficient may be a stack of matrices, the products broadcast)."""
    out = []
    for i in range(order + 1):
        acc = None
        for j in range(max(0, i - len(b) + 1), min(i, len(a) - 1) + 1):
            term = a[j] @ b[i - j]
            acc = term if acc is None else acc + term
        out.append(acc if acc is not None else np.zeros(a[0].shape[:-1] + b[0].shape[-1:]))
    return out


def series_inv(s: list[np.ndarray], order: int) -> list[np.ndarray]:
    """Coefficients 0 … ``order`` of the inverse of a matrix power series with invertible S0:
    Y0 = S0⁻¹, Yi = −S0⁻¹ Σ_{j=1}^{i} Sj Y(i−j)."""
    y = [np.linalg.inv(s[0])]
    for i in range(1, order + 1):
        acc = np.zeros_like(y[0])
        for j in range(1, min(i, len(s) - 1) + 1):
            acc = acc + s[j] @ y[i - j]
        y.append(-y[0] @ acc)
    return y


def _t(a: list[np.ndarray]) -> list[np.ndarray]:
    """Each coefficient transposed (its last two axes: a stack of matrices stays a stack, as
    the filter's certificate evaluates every table row at once)."""
    return [np.swapaxes(m, -1, -2) for m in a]


def _add(*series: list[np.ndarray]) -> list[np.ndarray]:
    order = max(len(s) for s in series)
    out = []
    for i in range(order):
        parts = [s[i] for s in series if i < len(s)]
        acc = parts[0]
        for p in parts[1:]:
            acc = acc + p
        out.append(acc)
    return out


def riccati_map_series(p: list[np.ndarray], phi: list[np.ndarray], gamma: list[np.ndarray],
                       q_d: np.ndarray, m_d: np.ndarray, r_d: np.ndarray,
                       order: int) -> list[np.ndarray]:
    """Coefficients 0 … ``order`` of F(P; θ) (module docstring) for series P, Φ, Γ."""
    pphi = series_mul(p, phi, order)                        # P Φ
    pgam = series_mul(p, gamma, order)                      # P Γ
    s = _add([r_d], series_mul(_t(gamma), pgam, order))     # R_d + Γᵀ P Γ
    cross = _add(series_mul(_t(gamma), pphi, order), [m_d.T])   # Γᵀ P Φ + M_dᵀ
    gain = series_mul(series_inv(s, order), cross, order)   # K(θ)
    out = _add(series_mul(_t(phi), pphi, order), [q_d])
    correction = series_mul(_t(cross), gain, order)
    return [out[i] - correction[i] for i in range(order + 1)]


class DiscreteThetaDLaw:
    """The discrete θ-D law over a discrete gain table. Implements
    :class:`fsw.laws.base.ControlLaw`."""

    name = "thetad"

    def __init__(self, plant: Plant, table: GainTable, settings: ThetaDSettings) -> None:
        settings.validate(table.n_terms)
        self.plant = plant
        self.table = table
        self.settings = settings
        self.n_terms = settings.n_terms
        tab = table.arrays
        self._tab = tab
        self._h = float(table.meta["sample_step"])
        self._reference = table.meta.get("sampled_model") == "reference"
        self._theta_pow = settings.theta ** np.arange(self.n_terms, dtype=float)
        self._theta = float(settings.theta)
        self._guard_on = settings.guard != "off"
        self._held: np.ndarray | None = None
        self._last_good: np.ndarray | None = None
        if settings.kernel == "numba":
            from fsw.laws.thetad_discrete_kernel import (carried_p0, discrete_step,
                                                         discrete_step_native, held_state,
                                                         pack_rows)

            self._point = SamplePoint(plant, self._h, settings.discrete_freeze, held_state)
            self._native = native_sdc_of(plant, settings)
            if self._native is not None:
                self._sdc = self._native.addresses            # state to command in one compiled call
                self._kernel = discrete_step_native
                self._series = self._series_native
            else:                                   # A(x), B(x) called from here
                self._kernel = discrete_step
                self._series = self._series_numba
            self._carry = carried_p0
            self._real_rows, self._cplx_rows = pack_rows(tab)
            self._params = np.array([self._h, self._theta])
            self._flags = np.array([int(self._reference), 0, int(self._guard_on)], dtype=np.int64)
            self._contrib = np.zeros((self.n_terms, plant.m))
            self._norms = np.zeros(self.n_terms)
        else:
            self._point = SamplePoint(plant, self._h, settings.discrete_freeze)
            self._native = None
            self._series = self._series_numpy
            self._carry = _carried_p0
        self._r = np.linalg.inv(tab["r_inv"])
        self._split = tuple(np.ascontiguousarray(a, dtype=float)
                            for a in (tab["a0"], tab["g0"], tab["q"], self._r))

    def reset(self) -> None:
        self._held = None
        self._last_good = None
        self._point.reset()

    def frozen_zoh(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The plant's SDC matrices at x, frozen and sampled with a zero-order hold over h."""
        a, b = self.plant.A(x), self.plant.B(x)
        n, m = b.shape
        f = np.zeros((n + m, n + m))
        f[:n, :n], f[:n, n:] = a, b
        e = sla.expm(f * self._h)
        return e[:n, :n], e[:n, n:]

    def sampled_plant(self, k: int, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Φ(x), Γ(x)) of interval k: the frozen ZOH at x; with a reference model, the row's
        time-varying (Φ0_k, Γ0_k) plus what the state adds to them frozen, the ZOH at x less the
        ZOH at the reference (state 0) in the current context."""
        phi, gamma = self.frozen_zoh(x)
        if not self._reference:
            return phi, gamma
        phi_ref, gamma_ref = self.frozen_zoh(np.zeros_like(x))
        return (self._tab["phi0"][k] + (phi - phi_ref),
                self._tab["gamma0"][k] + (gamma - gamma_ref))

    def command(self, k: int, p_hat: np.ndarray, phi: np.ndarray, gamma: np.ndarray,
                y: np.ndarray) -> np.ndarray:
        """u = −(R_d + Γᵀ P̂ Γ)⁻¹ (Γᵀ P̂ Φ + M_dᵀ) y (interval k's sampled cost)."""
        pg = p_hat @ gamma
        return -np.linalg.solve(self._tab["r_d"][k] + gamma.T @ pg,
                                (pg.T @ phi + self._tab["m_d"][k].T) @ y)

    def step(self, k: int, x: np.ndarray, max_terms: int | None = None,
             feedback: np.ndarray | None = None, s_ns: int | None = None) -> StepResult:
        """Discrete θ-D command at cycle ``k`` and state ``x`` (``s_ns`` is not used: the
        discrete law acts once per sample, at the row). A and B are frozen at
        :class:`SamplePoint`'s state for this sample; the gain multiplies ``feedback``
        (default ``x``)."""
        result = self._step(k, x, x if feedback is None else feedback, max_terms, s_ns)
        self._point.commanded(result.u)
        return result

    def _step(self, k: int, x: np.ndarray, y: np.ndarray, max_terms: int | None,
              s_ns: int | None) -> StepResult:
        """The step at state ``x`` (A and B frozen at its sample point), the gain applied to
        ``y``."""
        hold_gain = self.settings.unusable == "hold_gain"
        if self._held is not None:
            return self._applied(k, self._held, x, y, GUARD_HELD)
        if hold_gain and self._last_good is not None and not self._tab["usable"][k]:
            return self._applied(k, self._last_good, x, y, GUARD_UNUSABLE_HELD)
        n_req = self.n_terms if max_terms is None else max(1, min(self.n_terms, max_terms))
        contributions, norms, used, guard, partial = self._series(k, x, y, n_req,
                                                                  self.p_next(k, s_ns))
        if guard == GUARD_TRUNCATED and self.settings.guard == "hold":
            self._held = partial
            guard = GUARD_HELD
        elif hold_gain and guard == GUARD_NONE and used == self.n_terms:
            self._last_good = partial
        u = contributions[0].copy()
        for i in range(1, used):
            u += contributions[i]
        return StepResult(u, contributions, used, norms, guard)

    def p_next(self, k: int, s_ns: int | None) -> np.ndarray:
        """P0 at the end of this sample. On a row (``s_ns`` None or a grid point): the table's
        P0_{k+1}. Between rows, at s = k0·h + δ: the sample ends between rows k0 + 1 and
        k0 + 2, so P0_{k0+2} is carried back over the h − δ left to row k0 + 1 by one Riccati
        step of the split sampled over h − δ — exact at both ends (δ → 0 gives P0_{k0+1}, δ → h
        gives P0_{k0+2}), so the gain is continuous in s instead of jumping from row to row.
        A sample that ends past tf ends on S_f."""
        rows = self._tab["T0"]
        if s_ns is None:
            return rows[k + 1]
        dt, cycles = self.table.dt_ns, self.table.cycles
        k0, delta = divmod(int(s_ns), dt)
        if delta == 0:
            return rows[min(k0 + 1, cycles)]
        if k0 + 2 > cycles:
            return rows[cycles]
        a0, g0, q, r = self._split
        return self._carry(rows[k0 + 2], a0, g0, q, r, (dt - delta) * 1e-9)

    def _series_native(self, k: int, x: np.ndarray, y: np.ndarray, n_req: int,
                       p_next: np.ndarray):
        """The compiled twin of :meth:`_series_numpy` with the plant's compiled A and B
        (:mod:`fsw.native.sdc`): the sample point, A, B and the series in one call."""
        native = self._native
        self._flags[1] = n_req
        used, code, partial = self._kernel(
            self._sdc, native.ctx, np.ascontiguousarray(x, dtype=float),
            self._point.u_prev, self._point.half_step, np.ascontiguousarray(p_next),
            self._real_rows, self._cplx_rows, k, self._flags, self._params, self._theta_pow,
            np.ascontiguousarray(y, dtype=float), self._contrib, self._norms)
        return self._contrib.copy(), self._norms.copy(), used, GUARD_OF_CODE[code], partial

    def _series_numba(self, k: int, x: np.ndarray, y: np.ndarray, n_req: int,
                      p_next: np.ndarray):
        """The compiled twin of :meth:`_series_numpy` (A and B called from here)."""
        at = self._point.state(x)
        a_x = np.ascontiguousarray(self.plant.A(at), dtype=float)
        b_x = np.ascontiguousarray(self.plant.B(at), dtype=float)
        if self._reference:
            zero = np.zeros_like(x)
            a_ref = np.ascontiguousarray(self.plant.A(zero), dtype=float)
            b_ref = np.ascontiguousarray(self.plant.B(zero), dtype=float)
        else:
            a_ref, b_ref = a_x, b_x
        self._flags[1] = n_req
        used, code, partial = self._kernel(
            a_x, b_x, a_ref, b_ref, np.ascontiguousarray(p_next), self._real_rows,
            self._cplx_rows, k, self._flags, self._params, self._theta_pow,
            np.ascontiguousarray(y, dtype=float), self._contrib, self._norms)
        return self._contrib.copy(), self._norms.copy(), used, GUARD_OF_CODE[code], partial

    def _series_numpy(self, k: int, x: np.ndarray, y: np.ndarray, n_req: int,
                      p_next: np.ndarray):
        """(contributions, norms, terms used, guard code, P̂): the series, term by term, as the
        module docstring writes it."""
        phi, gamma = self.sampled_plant(k, self._point.state(x))
        m = gamma.shape[1]
        contributions = np.zeros((self.n_terms, m))
        norms = np.zeros(self.n_terms)
        theta = self.settings.theta
        p0 = p_next                                 # P0_{k+1} (the table's T0 rows), or between
        terms = [p0]
        norms[0] = float(np.linalg.norm(p0))
        u_prev = self.command(k, p0, phi, gamma, y)
        contributions[0] = u_prev
        partial = p0.copy()
        guard, used = GUARD_NONE, 1
        if n_req > 1 and not self._tab["usable"][k]:
            guard, n_req = GUARD_UNUSABLE, 1
        if n_req > 1:
            phi0, gamma0 = self._tab["phi0"][k], self._tab["gamma0"][k]
            phi_s = [phi0, (phi - phi0) / theta]
            gamma_s = [gamma0, (gamma - gamma0) / theta]
            q_d, m_d, r_d = self._tab["q_d"][k], self._tab["m_d"][k], self._tab["r_d"][k]
            v, w, mm = self._tab["lyap_v"][k], self._tab["lyap_w"][k], self._tab["lyap_m"][k]
            eps = self._tab["eps"][k]
            for i in range(1, n_req):
                rhs = riccati_map_series(terms + [np.zeros_like(p0)], phi_s, gamma_s,
                                         q_d, m_d, r_d, i)[i]
                term = stein_solve(v, w, mm, eps[i - 1] * 0.5 * (rhs + rhs.T))
                norms[i] = float(np.linalg.norm(self._theta_pow[i] * term))
                if self.settings.guard != "off" and not (norms[i] <= norms[i - 1]):
                    guard = GUARD_TRUNCATED         # its norm is reported, the term not used
                    break
                terms.append(term)
                candidate = partial + self._theta_pow[i] * term
                u_next = self.command(k, candidate, phi, gamma, y)
                contributions[i] = u_next - u_prev
                partial, u_prev, used = candidate, u_next, i + 1
        return contributions, norms, used, guard, partial

    def _applied(self, k: int, p_hat: np.ndarray, x: np.ndarray, y: np.ndarray,
                 guard: str) -> StepResult:
        phi, gamma = self.sampled_plant(k, self._point.state(x))
        contributions = np.zeros((self.n_terms, gamma.shape[1]))
        contributions[0] = self.command(k, p_hat, phi, gamma, y)
        return StepResult(contributions[0].copy(), contributions, 1, np.zeros(self.n_terms),
                          guard)


def _carried_p0(p_row, a0, g0, q, r, h):
    """P0 carried back over ``h`` from a row where it is ``p_row``: one Riccati step of the
    split and the cost sampled over h (the readable path; compiled:
    :func:`fsw.laws.thetad_discrete_kernel.carried_p0`)."""
    return riccati_step(p_row, *sample(a0, g0, q, r, h))[0]

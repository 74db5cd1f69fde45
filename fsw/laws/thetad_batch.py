"""The θ-D step for K cases at once (a batch axis), for campaigns in fast pacing.

Same series as :class:`fsw.laws.thetad.ThetaDLaw` (``_series_numpy``, docs/method.md), with
every matrix carrying a leading batch axis: the gain-table rows are gathered per case (so plants
scheduled on a state variable work too), the Lyapunov solves use each row's precomputed factor,
and the guard truncates each case's series on its own. The hold guard and the anytime budget are
not supported here (they are per-run, stateful decisions): the batched path refuses them.

Results equal the one-case law's to rounding (the summation order of ``einsum`` differs from the
matrix products'), tested to 1e-12 relative.
"""

from __future__ import annotations

import numpy as np

from fsw.errors import ConfigError
from fsw.gains.table import GainTable
from fsw.laws.thetad import ThetaDSettings, series_rhs
from fsw.plant import A_batch, B_batch, Plant


class BatchedThetaD:
    """θ-D commands for a batch of states.

    Parameters
    ----------
    plant : Plant
        Its ``A_batch``/``B_batch`` are used (vectorize them for speed).
    table : GainTable
    settings : ThetaDSettings
        ``guard`` must be ``truncate`` or ``off``.
    """

    def __init__(self, plant: Plant, table: GainTable, settings: ThetaDSettings) -> None:
        settings.validate(table.n_terms)
        if settings.guard == "hold":
            raise ConfigError("key 'guard': 'hold' latches per run; the batched path supports "
                              "'truncate' and 'off'")
        self.plant = plant
        self.n_terms = settings.n_terms
        tab = table.arrays
        self._tab = tab
        self._a0 = tab["a0"]
        self._g0 = tab["g0"]
        self._r_inv = tab["r_inv"]
        self._g0r = self._g0 @ self._r_inv
        self._g0_weight = self._g0r @ self._g0.T
        self._theta = float(settings.theta)
        self._theta_pow = self._theta ** np.arange(self.n_terms, dtype=float)
        self._guard = 0 if settings.guard == "off" else (
            2 if settings.guard_measure == "control" else 1)

    def step(self, k: np.ndarray, xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Commands (K, m) and terms used (K,) for gain rows ``k`` (K,) and states ``xs`` (K, n)."""
        u, used, _ = self.evaluate(k, xs)
        return u, used

    def evaluate(self, k: np.ndarray, xs: np.ndarray, a_x: np.ndarray | None = None,
                 b_x: np.ndarray | None = None, eps: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`step` and the guard's measure of every term: commands (K, m), terms used (K,)
        and sizes (K, n_terms), ‖θⁱ Ti‖_F or its share of u (``guard_measure``); the sizes of
        terms after a truncation are still computed, those of an unusable row's are 0.
        ``a_x``, ``b_x``: A and B at ``xs`` when the caller has them (default: the plant's);
        ``eps`` (K, n_terms − 1): D-term factors per case instead of the rows' (the automatic
        D-term design compares candidates this way)."""
        tab = self._tab
        n_cases, n = xs.shape
        b = B_batch(self.plant, xs) if b_x is None else b_x           # (K, n, m)
        rb = np.einsum("ij,knj->kin", self._r_inv, b)                # R⁻¹ Bᵀ, (K, m, n)
        terms = np.zeros((self.n_terms, n_cases, n, n))
        terms[0] = tab["T0"][k]
        contrib = -_share(rb, terms[0], xs)
        u = contrib.copy()
        norms_prev = self._norm(terms[0], contrib)
        sizes = np.zeros((n_cases, self.n_terms))
        sizes[:, 0] = norms_prev
        usable = np.asarray(tab["usable"][k], dtype=bool)
        alive = np.broadcast_to(usable & (self.n_terms > 1), (n_cases,)).copy()
        used = np.ones(n_cases, dtype=np.int64)
        if self.n_terms > 1 and alive.any():
            d_a = ((A_batch(self.plant, xs) if a_x is None else a_x) - self._a0) / self._theta
            d_g = (b - self._g0) / self._theta
            has_dg = bool(np.any(d_g))
            if has_dg:
                g1 = np.einsum("ij,kpj->kip", self._g0r, d_g)
                g1 = g1 + np.swapaxes(g1, 1, 2)
                g2 = np.einsum("kij,jl,kpl->kip", d_g, self._r_inv, d_g)
            eps = tab["eps"][k] if eps is None else eps
            one_row = np.ndim(k) == 0
            if one_row:                      # every case on one row: its inverse as one matrix
                op = lyapunov_operator(tab["lyap_v"][k], tab["lyap_w"][k], tab["lyap_m"][k])
            else:
                v, w, mm = tab["lyap_v"][k], tab["lyap_w"][k], tab["lyap_m"][k]
            for i in range(1, self.n_terms):
                rhs = series_rhs(terms, i, d_a, self._g0_weight,
                                 g1 if has_dg else None, g2 if has_dg else None)
                c = eps[..., i - 1, None, None] * rhs
                if one_row:
                    terms[i] = (c.reshape(n_cases, n * n) @ op.T).reshape(n_cases, n, n)
                else:
                    c_tilde = np.swapaxes(v, 1, 2) @ c @ v
                    terms[i] = (np.swapaxes(w, 1, 2) @ (c_tilde * mm) @ w).real
                share = -_share(rb, self._theta_pow[i] * terms[i], xs)
                norms = self._norm(self._theta_pow[i] * terms[i], share)
                sizes[:, i] = np.where(usable, norms, 0.0)
                if self._guard:
                    alive &= norms <= norms_prev
                u += np.where(alive[:, None], share, 0.0)
                used += alive
                norms_prev = norms
        return u, used, sizes

    def _norm(self, scaled_terms: np.ndarray, shares: np.ndarray) -> np.ndarray:
        if self._guard == 2:
            return np.linalg.norm(shares, axis=1)
        return np.linalg.norm(scaled_terms, axis=(1, 2))


def lyapunov_operator(v: np.ndarray, w: np.ndarray, m_inv: np.ndarray) -> np.ndarray:
    """The inverse Lyapunov (or Stein) operator of one gain row as a real (n², n²) matrix on
    row-major vec(C): vec(T) = op @ vec(C) for T = Wᵀ ((Vᵀ C V) ∘ M) W (the row's factor,
    :mod:`fsw.gains.lyapunov`). Equal to the factor's solve to rounding; cheaper when one row
    serves many right-hand sides."""
    n = v.shape[0]
    units = np.eye(n * n).reshape(n * n, n, n)
    cols = (w.T @ ((v.T @ units @ v) * m_inv) @ w).real
    return cols.reshape(n * n, n * n).T


def _share(rb: np.ndarray, term: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """R⁻¹Bᵀ · term · x per case, (K, m): two batched products (a three-operand einsum is
    several times slower)."""
    return np.einsum("kin,kn->ki", rb, np.einsum("knj,kj->kn", term, xs))

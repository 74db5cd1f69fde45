"""Where the θ-D filter's series converges: its certificate over a state envelope and every
filter-table row (docs/estimation.md, "Certificate"), the filter's counterpart of the law's
(:mod:`fsw.analysis.certificate`).

At filter row j and estimate x̂ the filter's covariance series P0⁻_j, P1, P2, … is built from
row j's P0⁻, Stein factors and ΔΦ(x̂) = Φ(x̂) − Φ0, Φ(x̂) = e^{F(x̂) h0} the model frozen at x̂
over the nominal interval h0 (:mod:`fsw.estimation.thetad_filter`). Its guard truncates at the
first term whose Frobenius norm is not below the previous one's; the certificate applies that
test to every term, at every row and every grid point:

* **converged** at (j, x): every term's norm is at most its predecessor's (the filter would
  use the whole series there);
* **ratio** at (j, x): the largest ratio of consecutive norms (inf where a term is not finite).

A row the design marked unusable flies P0⁻_j alone: converged, with a nan ratio. The filter's
actual interval differs from h0 where the independent variable's rate does (the RLV's ds/dt):
the certificate is of the nominal interval.

Rows are evaluated together (the matrix products broadcast over them), one grid point at a time.
"""

from __future__ import annotations

import warnings
from typing import Callable

import numpy as np

from fsw.analysis.certificate import Certificate, Envelope, ratio_test
from fsw.estimation.filter_table import FilterTable
from fsw.estimation.thetad_filter import frozen_hold
from fsw.laws.thetad_discrete import riccati_map_series
from fsw.plant import Plant


def _swap(a: np.ndarray) -> np.ndarray:
    return np.swapaxes(a, -1, -2)


def term_sizes(table: FilterTable, H: np.ndarray, V: np.ndarray, phi: np.ndarray,
               n_terms: int) -> np.ndarray:
    """‖Pi‖_F, i = 0 … n_terms − 1, at every row of ``table`` for an interval whose transition
    is ``phi``: (rows, n_terms); the filter's own recursion (its readable path's), every term
    kept (no guard)."""
    n = table.phi0.shape[0]
    rows = table.rows
    zero, no_cross = np.zeros((n, n)), np.zeros((n, H.shape[0]))
    phi_s = [table.phi0.T, (phi - table.phi0).T]
    gamma_s = [H.T]
    v, w, m = table.lyap_v, table.lyap_w, table.lyap_m
    terms = [table.p0]
    sizes = np.empty((rows, n_terms))
    sizes[:, 0] = np.linalg.norm(table.p0, axis=(1, 2))
    for i in range(1, n_terms):
        rhs = riccati_map_series(terms + [zero], phi_s, gamma_s, table.q_d, no_cross, V, i)[i]
        c = 0.5 * (rhs + _swap(rhs))
        term = (_swap(w) @ ((_swap(v) @ c @ v) * m) @ w).real        # the Stein solve, per row
        terms.append(term)
        sizes[:, i] = np.linalg.norm(term, axis=(1, 2))
    return sizes


def certify_filter(plant: Plant, table: FilterTable, H: np.ndarray, V: np.ndarray,
                   n_terms: int, envelope: Envelope, table_hash: str,
                   progress: Callable[[int, int], None] | None = None) -> Certificate:
    """The guard's ratio test at every filter row and grid state (module docstring)."""
    xs = envelope.grid()
    rows, points = table.rows, xs.shape[0]
    converged = np.zeros((rows, points), dtype=bool)
    ratio = np.zeros((rows, points), dtype=np.float32)
    usable = np.asarray(table.usable, dtype=bool)
    for g, x in enumerate(xs):
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            try:
                phi = frozen_hold(plant, x, table.h0)[0]
                sizes = term_sizes(table, H, V, phi, n_terms)
            except (np.linalg.LinAlgError, ValueError):
                sizes = np.full((rows, n_terms), np.inf)
        ok, worst = ratio_test(sizes)
        converged[:, g] = np.where(usable, ok, True)
        ratio[:, g] = np.where(usable, worst, np.nan)
        if progress is not None:
            progress(g + 1, points)
    meta = {"kind": "thetad_filter", "n_terms": int(n_terms), "plant": plant.name,
            "state_units": list(plant.state_units), "h0": float(table.h0)}
    return Certificate(envelope, converged, ratio, table_hash, meta)

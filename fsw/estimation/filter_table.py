"""The θ-D filter's table: the dual of the discrete law's design, run forward (docs/estimation.md,
"The θ-D filter").

For the split F0 (the gain table's A0) and a full-rank measurement y = H x + v, sampled over the
nominal interval h0 of one flight cycle (Φ0 = e^{F0 h0}; Q_d = ∫₀^h0 e^{F0 s} W e^{F0ᵀ s} ds,
Van Loan), the a-priori covariance recursion of the continuous-discrete Kalman filter, from
P⁻_0 = P0,

    P0⁻_{j+1} = Φ0 P0⁻_j Φ0ᵀ + Q_d − Φ0 P0⁻_j Hᵀ (V + H P0⁻_j Hᵀ)⁻¹ H P0⁻_j Φ0ᵀ,

is the discrete law's Riccati map (:func:`fsw.gains.discrete_riccati.riccati_step`) with Φ → Φ0ᵀ,
Γ → Hᵀ, M_d → 0, R_d → V, run forward: a row per flight cycle, by elapsed cycles, until the
rows stop changing (relative change ≤ :data:`CONVERGED` in the Frobenius norm: the filter's
steady state, held from there), the run's cycles are covered, or :data:`MAX_ROWS` are made. Per row, the Stein operator
S_j(P) = P − Φclᵀ P Φcl of the dual closed loop Φcl = Φ0ᵀ − Hᵀ K_j, K_j = (V + H P0⁻_j Hᵀ)⁻¹ H
P0⁻_j Φ0ᵀ (the error dynamics Φ0 − Φ0 L_j H transposed), factorized as the law's
(:func:`fsw.gains.lyapunov.factorize_stack`, ``operator = "stein"``); rows beyond the
conditioning limits are marked unusable (the filter flies P0⁻_j alone there).

The design runs offline, with the gain table's (:func:`filter_record`): the table holds it
beside the law's rows, under its own metadata entry ``filter`` (``kind = "thetad_filter"``,
the design's inputs, its rows) and arrays ``filter_*``, all under the table's content hash. The
flight software flies the stored rows once the inputs they were designed from are this run's
(:func:`stored_filter`, :func:`check_inputs`: a table designed for another W, V, H, P0, interval
or split is refused, naming the first difference); a table without them (written before they
were stored, or designed for a run without the θ-D filter) makes the flight software design
them when it is built, and the run says so.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fsw.errors import DesignError
from fsw.estimation.kalman import transition_and_noise
from fsw.gains.discrete_riccati import riccati_step
from fsw.gains.lyapunov import factorize_stack

#: relative change of a row below which the recursion has converged (its rows held after)
CONVERGED = 1e-13
#: rows designed at most (a covariance that keeps shrinking, as a constant disturbance's with
#: no process noise does, ~1/j, is held from there: a floor, slightly conservative)
MAX_ROWS = 4096
#: the conditioning limits of a row's Stein operator (the gain table's defaults)
COND_MAX, KAPPA_MAX = 1e12, 1e8


@dataclass(frozen=True)
class FilterTable:
    """The θ-D filter's offline part.

    Attributes
    ----------
    p0 : (N + 1, n, n)
        P0⁻_j, the a-priori covariance of the split's filter after j cycles.
    phi0, q_d : (n, n)
        The split's transition and process noise over the nominal interval ``h0``.
    h0 : float
        The nominal interval of one cycle, in the plant's independent variable.
    lyap_v, lyap_w, lyap_m : (N + 1, n, n) complex
        Each row's Stein factors.
    usable : (N + 1,) bool
        Rows whose operator is within the conditioning limits.
    converged : bool
        Whether the recursion reached its steady state within the rows (the last row held).
    """

    p0: np.ndarray
    phi0: np.ndarray
    q_d: np.ndarray
    h0: float
    lyap_v: np.ndarray
    lyap_w: np.ndarray
    lyap_m: np.ndarray
    usable: np.ndarray
    converged: bool

    @property
    def rows(self) -> int:
        """Rows designed (the last one is held beyond)."""
        return self.p0.shape[0]


def design_filter_table(split: np.ndarray, W: np.ndarray, V: np.ndarray, H: np.ndarray,
                        P0: np.ndarray, h0: float, max_rows: int) -> FilterTable:
    """The table of the module docstring for the split ``split`` (F0, (n, n)).

    Raises
    ------
    DesignError
        When a step's V + H P Hᵀ is singular or a row is not finite.
    """
    F0 = np.asarray(split, dtype=float)
    n, p = F0.shape[0], H.shape[0]
    phi0, q_d = transition_and_noise(F0, W, h0)
    dual_phi, dual_gamma, no_cross = phi0.T, H.T, np.zeros((n, p))
    rows = [0.5 * (P0 + P0.T)]
    gains = []
    converged = False
    for j in range(min(max(1, int(max_rows)), MAX_ROWS) - 1):
        try:
            nxt, gain = riccati_step(rows[-1], dual_phi, dual_gamma, q_d, no_cross, V)
        except np.linalg.LinAlgError as exc:
            raise DesignError(f"θ-D filter table: V + H P Hᵀ singular at row {j}") from exc
        if not np.all(np.isfinite(nxt)):
            raise DesignError(f"θ-D filter table: P not finite at row {j + 1}")
        gains.append(gain)
        change = float(np.linalg.norm(nxt - rows[-1]))
        rows.append(nxt)
        if change <= CONVERGED * float(np.linalg.norm(nxt)):
            converged = True
            break
    last = rows[-1]
    try:
        gains.append(np.linalg.solve(V + H @ last @ H.T, H @ last @ dual_phi))
    except np.linalg.LinAlgError as exc:
        raise DesignError(f"θ-D filter table: V + H P Hᵀ singular at row {len(rows) - 1}") \
            from exc
    p0 = np.stack(rows)
    closed = dual_phi[None] - dual_gamma[None] @ np.stack(gains)
    v, w, m, cond, kappa = factorize_stack(closed, workers=1, operator="stein")
    usable = (np.isfinite(cond) & (cond <= COND_MAX) & np.isfinite(kappa) & (kappa <= KAPPA_MAX))
    return FilterTable(p0=p0, phi0=phi0, q_d=q_d, h0=float(h0), lyap_v=v, lyap_w=w, lyap_m=m,
                       usable=usable, converged=converged)


#: the gain table's metadata ``filter.kind`` of a θ-D filter table
FILTER_KIND = "thetad_filter"
#: a θ-D filter table's arrays in the gain table (fsw.gains.table.FILTER_ARRAY_NAMES) ->
#: FilterTable field
FILTER_ARRAYS = {"filter_p0": "p0", "filter_phi0": "phi0", "filter_q_d": "q_d",
                 "filter_lyap_v": "lyap_v", "filter_lyap_w": "lyap_w",
                 "filter_lyap_m": "lyap_m", "filter_usable": "usable"}


def filter_inputs(split: np.ndarray, settings) -> dict:
    """What a filter table is designed from, as JSON values: the split F0, W, V, H, P0 (lists),
    the nominal interval ``h0`` and the rows it may hold (``settings``: the run's
    :class:`~fsw.estimation.base.NavigationSettings`)."""
    def listed(a):
        return np.asarray(a, dtype=float).tolist()

    return {"split": listed(split), "W": listed(settings.W), "V": listed(settings.V),
            "H": listed(settings.H), "P0": listed(settings.P0), "h0": float(settings.h),
            "max_rows": int(min(max(1, int(settings.rows)), MAX_ROWS))}


def design_for(split: np.ndarray, settings) -> FilterTable:
    """The table of :func:`design_filter_table` for ``settings`` about ``split``."""
    return design_filter_table(split, settings.W, settings.V, settings.H, settings.P0,
                               settings.h, settings.rows)


def filter_record(table: FilterTable, inputs: dict) -> tuple[dict, dict[str, np.ndarray]]:
    """(the gain table's ``filter`` metadata, its ``filter_*`` arrays) of ``table`` designed
    from ``inputs`` (:func:`filter_inputs`)."""
    meta = {"kind": FILTER_KIND, "rows": int(table.rows), "n": int(table.p0.shape[1]),
            "h0": float(table.h0), "converged": bool(table.converged), "inputs": inputs}
    arrays = {name: np.ascontiguousarray(getattr(table, field))
              for name, field in FILTER_ARRAYS.items()}
    return meta, arrays


def stored_filter(meta: dict, arrays: dict[str, np.ndarray]) -> tuple[FilterTable, dict] | None:
    """(the filter table, the inputs it was designed from) a gain table holds, or None."""
    record = meta.get("filter")
    if not record or record.get("kind") != FILTER_KIND:
        return None
    fields = {field: arrays[name] for name, field in FILTER_ARRAYS.items()}
    return (FilterTable(h0=float(record["h0"]), converged=bool(record["converged"]), **fields),
            record["inputs"])


def check_inputs(stored: dict, wanted: dict) -> None:
    """Refuse a stored filter table designed from other inputs than this run's, naming the
    first that differs (exactly: a table is flown only for the design it is).

    Raises
    ------
    ConfigError
    """
    from fsw.errors import ConfigError

    for key in ("split", "H", "W", "V", "P0", "h0", "max_rows"):
        if stored.get(key) != wanted[key]:
            what = {"split": "the split F0 (the gain table's A0)", "h0": "the nominal interval",
                    "max_rows": "the rows it may hold"}.get(key, f"navigation.{key}")
            raise ConfigError(f"the gain table's θ-D filter table was designed for another "
                              f"{what}: {stored.get(key)!r}, this run's is {wanted[key]!r}; "
                              f"design the table again (drop --gains, or 'thetad design')")


def filter_split(a0: np.ndarray, g0: np.ndarray, settings) -> np.ndarray:
    """The split the filter table is designed about: the gain table's A0, or with input-
    disturbance states the augmented plant's [[A0, g0], [0, 0]]
    (:func:`fsw.estimation.augmented.augmented_split`)."""
    if settings.disturbance:
        from fsw.estimation.augmented import augmented_split

        return augmented_split(a0, g0)
    return np.asarray(a0, dtype=float)


def with_filter_table(table, settings):
    """The gain table ``table`` (:class:`fsw.gains.table.GainTable`) with the θ-D filter's
    table for ``settings`` designed about its split and stored beside the law's rows."""
    from fsw.gains.table import GainTable

    split = filter_split(table.arrays["a0"], table.arrays["g0"], settings)
    record, arrays = filter_record(design_for(split, settings), filter_inputs(split, settings))
    return GainTable(meta={**table.meta, "filter": record}, arrays={**table.arrays, **arrays})

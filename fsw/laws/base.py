"""The interface every control law implements, and what one step returns."""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np

#: Guard outcomes of one step (telemetry codes).
GUARD_NONE = "none"            # every requested term used
GUARD_TRUNCATED = "truncated"  # the series stopped decreasing; later terms dropped this cycle
GUARD_HELD = "held"            # the law is holding the last good gain (latched)
GUARD_UNUSABLE = "unusable"    # the gain table marks this cycle ill-conditioned: T0 alone
GUARD_UNUSABLE_HELD = "unusable_held"  # ill-conditioned cycle: the last full-series gain held
GUARD_SOLVE_FAILED = "solve_failed"  # the per-cycle solve failed; last command held


class StepResult(NamedTuple):
    """One control step's output (a NamedTuple: cheap to build on the flight path).

    Attributes
    ----------
    u : (m,) array
        The command, in control units.
    contributions : (n_terms, m) array
        Each series term's share of ``u`` (rows sum to ``u`` exactly, in order); rows of terms
        not evaluated are zero. The FSDRE law has a single row.
    terms_used : int
        Number of rows that contributed.
    term_norms : (n_terms,) array
        Frobenius norm of each evaluated term matrix (θ-scaled); zero where not evaluated.
    guard : str
        One of the ``GUARD_*`` codes.
    """

    u: np.ndarray
    contributions: np.ndarray
    terms_used: int
    term_norms: np.ndarray
    guard: str


class ControlLaw(Protocol):
    """A control law evaluated once per cycle k on the gain table's grid."""

    name: str
    n_terms: int

    def step(self, k: int, x: np.ndarray, max_terms: int | None = None,
             feedback: np.ndarray | None = None, s_ns: int | None = None) -> StepResult:
        """Command for cycle ``k`` (0 ≤ k < N, the nearest gain row) at the measured state ``x``
        (n,), evaluating at most ``max_terms`` series terms (an anytime budget; laws with one
        term ignore it). The gain, evaluated at ``x``, multiplies ``feedback`` (default ``x``).
        ``s_ns`` is the exact position on the grid (0 ≤ s_ns ≤ tf_ns, grid units) where the
        time-to-go is taken; default the row's grid point k·dt."""
        ...

    def reset(self) -> None:
        """Forget any state latched during a run (held gains, last command)."""
        ...

"""A gain table's design as a run resolves it from its keys, before the initial state is known.

The design reads the plant, the weights, the grid, the series length, the D terms, the
conditioning limits, the form, and the constant split (A0, g0) of the SDC factorization. The
split may be taken about the initial flight-model state x0 (``split = "x0"``, or a plant that
declares no split of its own), and x0 may be the truth's first measurement, known only once the
truth is built. So a run's plan holds a :class:`DesignSpec` (every key already checked), and
:meth:`DesignSpec.inputs` completes it about x0 into the :class:`~fsw.gains.design.DesignInputs`
the design and the table check read.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fsw.gains.design import DesignInputs
from fsw.plant import (Plant, check_factorization, constant_split, declared_split,
                       evaluate_checked, reference_context_of)
from fsw.weights import Weights

#: How the constant split is chosen: the plant's declared one (else A, B at x0), or A(x0), B(x0).
SPLITS = ("declared", "x0")


@dataclass(frozen=True)
class DesignSpec:
    """Everything a gain table is designed from but the state its split is taken about.

    Attributes
    ----------
    plant : Plant
        The flight model.
    weights : Weights
    dt_ns, tf_ns : int
        Grid step and horizon, nano-units of the plant's schedule variable.
    n_terms : int
    d_terms : bool or "auto"
        The D terms as the scenario asks: on, off, or chosen at design time
        (:mod:`fsw.analysis.d_terms_auto`; the table is designed without them first).
    d_k : float or "auto"
    d_l : float
        1/s (1/schedule unit).
    cond_max, kappa_max : float
    ill_conditioned : str
    form : str
        "continuous" or "discrete".
    split : str
        One of :data:`SPLITS`.
    factorization_tol : float
        The relative residual of A(x) x = f(x) allowed around x0 (checked before a design).
    x0 : (n,) array or None
        The configured initial state (None: the truth's first measurement, ``x0 = "measured"``).
    """

    plant: Plant
    weights: Weights
    dt_ns: int
    tf_ns: int
    n_terms: int
    d_terms: bool | str
    d_k: float | str
    d_l: float
    cond_max: float
    kappa_max: float
    ill_conditioned: str
    form: str
    split: str
    factorization_tol: float
    x0: np.ndarray | None

    @property
    def split_needs_x0(self) -> bool:
        """Whether the split depends on x0 (not the plant's own declared pair)."""
        return self.split != "declared" or any(v is None for v in declared_split(self.plant))

    def split_at(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(A0, g0) per :attr:`split` about ``x0``."""
        if self.split == "declared":
            return constant_split(self.plant, x0)
        _, a_x0, b_x0 = evaluate_checked(self.plant, x0)
        return a_x0, b_x0

    def inputs(self, x0: np.ndarray, check: bool = True) -> DesignInputs:
        """The design inputs about the initial flight-model state ``x0``, after checking the
        plant's SDC factorization around it (``check``: the design does; a table's check of a
        split already designed need not)."""
        x0 = np.asarray(x0, dtype=float)
        if check:
            check_factorization(self.plant, x0, self.factorization_tol)
        return self._with_split(*self.split_at(x0))

    def expected(self, x0: np.ndarray | None = None) -> tuple[DesignInputs, bool]:
        """What a table designed for this spec holds, and whether its split can be compared:
        about ``x0`` (None: the configured one). Where no x0 is known (``x0 = "measured"``,
        none given) and the split depends on it, the split is left out (zeros, False)."""
        x0 = self.x0 if x0 is None else np.asarray(x0, dtype=float)
        if not self.split_needs_x0:
            a0, g0 = (np.asarray(v, dtype=float) for v in declared_split(self.plant))
            return self._with_split(a0, g0), True
        if x0 is None:
            n, m = self.plant.n, self.plant.m
            return self._with_split(np.zeros((n, n)), np.zeros((n, m))), False
        return self._with_split(*self.split_at(x0)), True

    def _with_split(self, a0: np.ndarray, g0: np.ndarray) -> DesignInputs:
        plant = self.plant
        z0 = reference_context_of(plant) if self.form == "discrete" else None
        reference = ({} if z0 is None else
                     {"reference_dynamics": plant.reference_dynamics, "reference_z0": z0})
        return DesignInputs(
            plant_name=plant.name, plant_params=dict(plant.p), a0=a0, g0=g0,
            weights=self.weights, dt_ns=self.dt_ns, tf_ns=self.tf_ns, n_terms=self.n_terms,
            d_terms=self.d_terms is True, d_k=self.d_k, d_l=self.d_l, cond_max=self.cond_max,
            kappa_max=self.kappa_max, ill_conditioned=self.ill_conditioned,
            schedule=tuple(plant.schedule), form=self.form, **reference)

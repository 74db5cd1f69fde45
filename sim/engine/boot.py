"""The gain table a run's flight software boots from: designed offline (or the design cache's
copy of the same design), then loaded and held against the design it must be.

The initial flight-model state is resolved here once: the configured x0, or (``x0 =
"measured"``) the plant's state for the truth's first, noise-free measurement. The design is
completed about it (:meth:`fsw.gains.spec.DesignSpec.inputs`), and the table the flight software
boots from is checked against its design basis (:func:`fsw.gains.match.load_matching`).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np

from config.plan import RunPlan
from fsw.errors import GainTableError
from fsw.gains import table as gain_table
from fsw.gains.design import DesignInputs, design_gain_table
from fsw.gains.match import load_matching
from fsw.gains.table import GainTable
from sim.engine import design_cache
from sim.engine.vehicles import initial_state


@dataclass(frozen=True)
class BootedTable:
    """The table a run boots from and how it came to be."""

    table: GainTable
    #: wall time of the design and save, s (None: booted from an existing table)
    design_s: float | None
    #: whether the design was the cache's (nothing designed)
    cached: bool


def design_table(plan: RunPlan, x0: np.ndarray, inputs: DesignInputs | None = None
                 ) -> GainTable:
    """The plan's gain table designed about ``x0`` (offline; ``inputs``: its design inputs
    about x0 when already made and checked), with its D terms chosen at design time when
    ``d_terms = "auto"``, and the θ-D filter's table beside it for a run flown on that filter
    (:func:`fsw.estimation.filter_table.with_filter_table`)."""
    table = design_gain_table(plan.design.inputs(x0) if inputs is None else inputs)
    if plan.auto_d is not None:
        from fsw.analysis.d_terms_auto import with_chosen_d_terms

        table = with_chosen_d_terms(table, plan.plant, x0, plan.auto_d)
    if plan.cfg.estimator == "thetad":
        from fsw.estimation.filter_table import with_filter_table

        table = with_filter_table(table, plan.navigation)
    return table


def _design_into(plan: RunPlan, x0: np.ndarray, gains_path: str | os.PathLike[str],
                 use_cache: bool) -> str | None:
    """Write the plan's table to ``gains_path``: the design cache's copy when it holds this
    design (its key returned), else designed now and kept there (None)."""
    inputs = plan.design.inputs(x0)            # the design's checks, on a hit too
    key = design_cache.design_key(plan, inputs, x0)
    if use_cache and key is not None and design_cache.fetch(key, gains_path):
        return key
    gain_table.save(design_table(plan, x0, inputs), gains_path)
    if key is not None:
        design_cache.store(key, gains_path)
    return None


def boot_table(plan: RunPlan, gains_path: str | os.PathLike[str], design: bool) -> BootedTable:
    """The table the run's flight software boots from: designed into ``gains_path`` first
    (``design``), then loaded and checked against the plan's design basis. A damaged cache entry
    is forgotten and the table designed anew.

    Raises
    ------
    ConfigError
        The table was not designed for this run (the first difference named).
    GainTableError
        The file is unreadable, damaged or altered.
    """
    design_s, cached = None, None
    if design:
        import fsw.gains.riccati  # noqa: F401  the design's ODE solver (scipy.integrate), imported
        #                            here so that design_s excludes it: start-up, as for the loop
        t0 = time.perf_counter()
        x0 = initial_state(plan)
        cached = _design_into(plan, x0, gains_path, use_cache=True)
        design_s = time.perf_counter() - t0
    basis = plan.table_basis
    x0_basis = x0 if design and basis is plan else initial_state(basis)
    try:
        table = load_matching(gains_path, basis.design, x0_basis)
    except GainTableError:
        if cached is None:
            raise
        design_cache.forget(cached)            # a damaged cache entry: forgotten, designed
        t0 = time.perf_counter()
        cached = _design_into(plan, x0, gains_path, use_cache=False)
        design_s = time.perf_counter() - t0
        table = load_matching(gains_path, basis.design, x0_basis)
    return BootedTable(table, design_s, cached is not None)

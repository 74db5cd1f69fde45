"""Is this gain table the one designed for this plant and these design inputs?

A table records everything that shaped it: the plant's name and parameters, n and m, the grid
(its schedule variable, dt and tf), the form, the series length, the D terms, the conditioning
limits and policy (its metadata), and the constant split and weights themselves (its arrays
``a0``, ``g0``, ``q``, ``s_f``, ``r_inv``). The flight software compares each of them with what
the scenario it flies would design before it boots (:func:`first_difference`): a table from
another plant, other weights, another split, horizon or D-term choice is refused with the first
difference named, not flown.

Every table holds these entries, so every table is compared the same way.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from fsw.errors import ConfigError
from fsw.gains import table as gain_table
from fsw.gains.design import DesignInputs
from fsw.gains.spec import DesignSpec
from fsw.gains.table import GainTable

#: Relative tolerance of the array comparison (the split and the weights): the scenario's
#: design recomputes them with the same code, bit for bit on one machine; the margin admits a
#: table designed with another BLAS or numpy, far below any design change that matters.
ARRAY_RTOL = 1e-9

#: The D-term choices a scenario can make (its ``d_terms`` key).
D_TERM_MODES = (True, False, "auto")


def _canonical(value: Any) -> Any:
    """``value`` as JSON would carry it (tuples as lists, keys as strings)."""
    return json.loads(json.dumps(value, sort_keys=True))


def _differs(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape:
        return True
    scale = max(float(np.max(np.abs(b), initial=0.0)), 1e-300)
    return not np.all(np.abs(a - b) <= ARRAY_RTOL * scale)


def _auto_d_k(table: GainTable) -> float:
    """The seed's k = 1 − 1/‖T0 A0 + A0ᵀ T0‖₂ at t0, from the table's own first row (the
    design's formula on the design's numbers, so the same bits)."""
    t0, a0 = table.arrays["T0"][0], table.arrays["a0"]
    return 1.0 - 1.0 / float(np.linalg.norm(t0 @ a0 + a0.T @ t0, 2))


def first_difference(table: GainTable, expected: DesignInputs, d_terms_mode: Any,
                     split_known: bool = True) -> str | None:
    """The first design input in which ``table`` differs from ``expected``, in words, or None.

    Parameters
    ----------
    table : GainTable
    expected : DesignInputs
        What the scenario being flown would design from.
    d_terms_mode : True, False or "auto"
        The scenario's ``d_terms`` key: "auto" tables record the automatic choice
        (``d_terms_auto``) and its k, l are not compared.
    split_known : bool
        False when ``expected``'s split could not be evaluated where the check runs (a flight
        process whose initial state is the truth's first measurement, not known before the
        first frame): ``a0`` and ``g0`` are then not compared.
    """
    meta = table.meta
    if meta.get("plant") != expected.plant_name:
        return f"plant {meta.get('plant')!r}, this scenario flies {expected.plant_name!r}"
    params = _canonical(expected.plant_params)
    theirs = meta.get("plant_params", {})
    if theirs != params:
        keys = sorted(set(params) | set(theirs), key=str)
        key = next(k for k in keys if theirs.get(k) != params.get(k))
        return (f"plant parameter {key!r} = {theirs.get(key)!r}, this scenario has "
                f"{params.get(key)!r}")
    n, m = expected.g0.shape
    for key, value in (("n", n), ("m", m)):
        if meta.get(key) != value:
            return f"{key} = {meta.get(key)!r}, this plant has {value}"
    schedule = {"variable": expected.schedule[0], "unit": expected.schedule[1]}
    if meta.get("schedule", {"variable": "t", "unit": "s"}) != schedule:
        return f"schedule {meta.get('schedule')!r}, this plant is scheduled on {schedule!r}"
    for key, value in (("dt_ns", expected.dt_ns), ("tf_ns", expected.tf_ns)):
        if meta.get(key) != value:
            return f"grid {key} = {meta.get(key)!r} nano-units, this scenario's is {value}"
    if table.form != expected.form:
        return f"form {table.form!r}, this scenario flies {expected.form!r}"
    if expected.form == "discrete":
        sampled = "split" if expected.reference_dynamics is None else "reference"
        if meta.get("sampled_model") != sampled:
            return f"sampled model {meta.get('sampled_model')!r}, this scenario's is {sampled!r}"
    if meta.get("n_terms") != expected.n_terms:
        return f"n_terms = {meta.get('n_terms')!r}, this scenario's is {expected.n_terms}"
    for key, value in (("cond_max", expected.cond_max), ("kappa_max", expected.kappa_max),
                       ("ill_conditioned", expected.ill_conditioned)):
        if meta.get(key) != value:
            return f"{key} = {meta.get(key)!r}, this scenario's is {value!r}"
    reason = _d_terms_difference(table, expected, d_terms_mode)
    if reason is not None:
        return reason
    w = expected.weights
    arrays = [("q", w.Q, "Q"), ("s_f", w.S_f, "S_f"), ("r_inv", np.linalg.inv(w.R), "R⁻¹")]
    if split_known:
        arrays = [("a0", expected.a0, "the split's A0"), ("g0", expected.g0, "the split's g0")
                  ] + arrays
    for name, value, words in arrays:
        if _differs(table.arrays[name], value):
            return (f"{words} differs: the table's {np.asarray(table.arrays[name]).tolist()}, "
                    f"this scenario's {np.asarray(value).tolist()}")
    return None


def load_matching(gains_path: str | os.PathLike[str], spec: DesignSpec,
                  x0: np.ndarray | None = None) -> GainTable:
    """Load the gain table the flight software boots from, refusing one not designed for
    ``spec`` (the run's design basis: a campaign case flies its campaign's nominal table),
    compared input by input (:func:`first_difference`) about ``x0``, the basis's initial
    flight-model state (None: :meth:`DesignSpec.expected`'s rule).

    Raises
    ------
    ConfigError
        The table differs from what ``spec`` designs (the first difference named).
    GainTableError
        The file is unreadable, damaged or altered.
    """
    table = gain_table.load(Path(gains_path))
    if table.dt_ns != spec.dt_ns or table.tf_ns != spec.tf_ns:
        raise ConfigError(f"gain table '{gains_path}': grid dt={table.dt_ns}, tf={table.tf_ns} "
                          f"(nano-units) does not match the scenario's dt={spec.dt_ns}, "
                          f"tf={spec.tf_ns}")
    expected, split_known = spec.expected(x0)
    reason = first_difference(table, expected, spec.d_terms, split_known)
    if reason is not None:
        raise ConfigError(f"gain table '{gains_path}' was not designed for this scenario: "
                          f"{reason}; design one for it (thetad design, or run without --gains)")
    return table


def _d_terms_difference(table: GainTable, expected: DesignInputs, mode: Any) -> str | None:
    meta = table.meta
    if mode == "auto":
        if "d_terms_auto" not in meta:
            return "D terms chosen by hand, this scenario chooses them automatically (d_terms = \"auto\")"
        return None
    if "d_terms_auto" in meta:
        return f"D terms chosen automatically, this scenario's d_terms = {str(mode).lower()}"
    if bool(meta.get("d_terms")) != bool(mode):
        return (f"d_terms = {str(bool(meta.get('d_terms'))).lower()}, this scenario's is "
                f"{str(bool(mode)).lower()}")
    if not mode:
        return None
    k = _auto_d_k(table) if expected.d_k == "auto" else float(expected.d_k)
    if not isinstance(meta.get("d_k"), (int, float)) or _differs(meta["d_k"], k):
        return f"D-term k = {meta.get('d_k')!r}, this scenario's is {k!r} (d_k = {expected.d_k!r})"
    if meta.get("d_l") != expected.d_l:
        return f"D-term l = {meta.get('d_l')!r}, this scenario's is {expected.d_l!r}"
    return None

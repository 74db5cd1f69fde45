"""Rerun rows of a run (:mod:`telemetry.rerun_sink`): one layout for saved, live and replayed runs.

A row is ``[truth state…, command…, step time (µs), flight-model state…]``; the flight-model
group is present only when the truth's state is not the flight model's (RLV, J2).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from telemetry.rerun_sink import Layout


def layout_for(truth_names: Sequence[str], control_names: Sequence[str],
               model_names: Sequence[str]) -> Layout:
    """The layout of rows for these names (``model_names`` empty: no model group)."""
    truth_names, control_names = list(truth_names), list(control_names)
    nt, nu = len(truth_names), len(control_names)
    series = {"state": {n: i for i, n in enumerate(truth_names)},
              "command": {n: nt + i for i, n in enumerate(control_names)},
              "timing": {"step_us": nt + nu}}
    if model_names:
        series["model"] = {n: nt + nu + 1 + i for i, n in enumerate(model_names)}
    plots = ({"altitude_over_downrange": (truth_names.index("X"), truth_names.index("h"))}
             if "X" in truth_names and "h" in truth_names else {})
    bodies = {b: truth_names.index(f"{b}_rx") for b in ("chief", "deputy")
              if f"{b}_rx" in truth_names}
    return Layout(series, plots, bodies)


def model_names_of(model_names: Sequence[str], truth_names: Sequence[str]) -> tuple[str, ...]:
    """The flight-model names to show, or () when they are the truth's."""
    return () if tuple(model_names) == tuple(truth_names) else tuple(model_names)


def row_of(truth_state: np.ndarray, u: np.ndarray, step_ns: int, x_model: np.ndarray | None,
           n_model: int) -> np.ndarray:
    """One cycle's row (``x_model`` truncated to the model's ``n_model`` states)."""
    parts = [np.asarray(truth_state, dtype=float), np.asarray(u, dtype=float), [step_ns / 1e3]]
    if n_model:
        parts.append(np.asarray(x_model, dtype=float)[:n_model])
    return np.concatenate(parts)

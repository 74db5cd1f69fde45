"""Rerun rows of a run (:mod:`telemetry.rerun_sink`): one layout for saved, live and replayed runs.

A row is ``[truth state…, command…, step time (µs), flight-model state…]``; the flight-model
group is present only when the truth's state is not the flight model's (RLV, J2).
"""

from __future__ import annotations

import os
from typing import Sequence

import numpy as np

from telemetry.rerun_sink import Layout, write_rrd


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


def model_names_of(plant, truth_names: Sequence[str]) -> tuple[str, ...]:
    """The flight-model names to show, or () when they are the truth's."""
    return () if tuple(plant.state_names) == tuple(truth_names) else tuple(plant.state_names)


def row_of(truth_state: np.ndarray, u: np.ndarray, step_ns: int, x_model: np.ndarray | None,
           n_model: int) -> np.ndarray:
    """One cycle's row (``x_model`` truncated to the model's ``n_model`` states)."""
    parts = [np.asarray(truth_state, dtype=float), np.asarray(u, dtype=float), [step_ns / 1e3]]
    if n_model:
        parts.append(np.asarray(x_model, dtype=float)[:n_model])
    return np.concatenate(parts)


def rows_of(result) -> tuple[Layout, np.ndarray]:
    """Layout and (K, C) rows of a RunResult (K = cycles)."""
    plant = result.scenario.plant
    k = result.u.shape[0]
    model = model_names_of(plant, result.truth_state_names)
    if model and result.x.shape[1] < len(model):
        model = model[: result.x.shape[1]]
    layout = layout_for(result.truth_state_names, plant.control_names, model)
    rows = np.column_stack([result.truth_state[:k], result.u, result.step_ns / 1e3]
                           + ([result.x[:k, :len(model)]] if model else []))
    return layout, rows


def save_recording(result, path: str | os.PathLike[str]) -> None:
    """Write the run's .rrd."""
    layout, rows = rows_of(result)
    write_rrd(path, layout, np.arange(rows.shape[0]), result.t_ns[: rows.shape[0]], rows,
              recording_id=result.table_hash[:16])

"""Robustness sweeps: one scenario run over a grid of initial conditions or settings.

``thetad sweep rlv --vary h0=8000:12000:5`` runs the scenario once per value (several ``--vary``
make the full grid), prints a table of outcomes, and writes ``sweep.json`` and ``sweep.png``
(the histories of the scenario's plotted truth states over its plot axis, one line per case, like
the seed's Figures 3.6–3.9) to the output directory.

A sweep key is a scenario key with a number value (``n_terms``, ``dt`` …), ``x0[i]``, or an alias
from the scenario's ``sweep`` table, e.g. ``h0 = {key = "x0", index = 2, unit = "ft"}``,
``gamma0 = {key = "x0", index = 1, scale = 0.017453292519943295, unit = "deg"}`` (the value is
given in deg and stored in rad), ``X0 = {key = "truth_params.X0", unit = "ft"}``.
"""

from __future__ import annotations

import copy
import itertools
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from fsw.errors import ConfigError
from sim.engine.run import RunResult, run_scenario
from config.scenario import load_scenario
from sim.engine.summary import summarize


@dataclass(frozen=True)
class Axis:
    """One swept quantity: its name, values (in its display unit) and how it maps to the config."""

    name: str
    values: tuple[float, ...]
    key: str
    index: int | None = None
    scale: float = 1.0
    unit: str = ""


def parse_vary(text: str, aliases: dict[str, Any]) -> Axis:
    """Parse ``NAME=start:stop:count`` (inclusive, count ≥ 1) or ``NAME=v1,v2,...``.

    Raises
    ------
    ConfigError
        Naming the bad text.
    """
    if "=" not in text:
        raise ConfigError(f"--vary {text!r}: expected NAME=start:stop:count or NAME=v1,v2,...")
    name, spec = (part.strip() for part in text.split("=", 1))
    try:
        if ":" in spec:
            start, stop, count = spec.split(":")
            n = int(count)
            if n < 1:
                raise ValueError
            values = tuple(float(v) for v in np.linspace(float(start), float(stop), n))
        else:
            values = tuple(float(v) for v in spec.split(","))
    except ValueError:
        raise ConfigError(f"--vary {text!r}: values must be start:stop:count (count >= 1) "
                          f"or a comma-separated list of numbers") from None
    if name in aliases:
        a = aliases[name]
        if not isinstance(a, dict) or "key" not in a:
            raise ConfigError(f"scenario sweep alias '{name}': expected a table with 'key'")
        return Axis(name, values, str(a["key"]), a.get("index"), float(a.get("scale", 1.0)),
                    str(a.get("unit", "")))
    m = re.fullmatch(r"([A-Za-z_][A-Za-z0-9_.]*)\[(\d+)\]", name)
    if m:
        return Axis(name, values, m.group(1), int(m.group(2)))
    return Axis(name, values, name)


def apply_axis(values: dict[str, Any], axis: Axis, value: float) -> None:
    stored = value * axis.scale
    head, dot, tail = axis.key.partition(".")
    target, key = (values[head], tail) if dot else (values, head)
    if axis.index is None:
        current = target.get(key)
        target[key] = int(stored) if isinstance(current, int) and float(stored).is_integer() \
            else stored
        return
    seq = list(target.get(key, []))
    if not 0 <= axis.index < len(seq):
        raise ConfigError(f"--vary {axis.name}: index {axis.index} outside '{axis.key}' "
                          f"(length {len(seq)})")
    seq[axis.index] = stored
    target[key] = seq


@dataclass
class SweepCase:
    """One case of a sweep: the swept values and the run's summary."""

    inputs: dict[str, float]
    summary: dict[str, Any]
    result: RunResult


def run_sweep(scenario_name: str, axes: list[Axis], overrides: dict[str, Any], out_dir: Path,
              progress: Callable[[int, int], None] | None = None) -> list[SweepCase]:
    """Run every combination of the axes' values (each case its own gain table)."""
    base = load_scenario(scenario_name, overrides)
    combos = list(itertools.product(*(a.values for a in axes)))
    cases = []
    for i, combo in enumerate(combos):
        values = copy.deepcopy(base.overrides)
        for axis, value in zip(axes, combo):
            head = axis.key.partition(".")[0]
            if head not in base.values:
                raise ConfigError(f"--vary {axis.name}: unknown scenario key '{head}'")
            values.setdefault(head, copy.deepcopy(base.values[head]))
            apply_axis(values, axis, value)
        scenario = load_scenario(scenario_name, values)
        result = run_scenario(scenario, out_dir / f"gains-{i:04d}.npz")
        cases.append(SweepCase({a.name: v for a, v in zip(axes, combo)}, summarize(result), result))
        if progress is not None:
            progress(i + 1, len(combos))
    return cases


def outcome_columns(summary: dict[str, Any]) -> dict[str, Any]:
    """The flat outcome figures shown for one case (with an estimator: its RMS error per
    state and mean NEES)."""
    from sim.truth.outcomes import outcome_of

    from sim.studies.outcomes import estimation_figures, trip_counts

    return {"cost": summary["cost"], **outcome_of(summary).columns(summary),
            "u_max": max(summary["u_max_abs"]), **trip_counts(summary),
            **estimation_figures(summary)}


def plot_sweep(cases: list[SweepCase], path: Path, x_name: str, y_names: list[str],
               title: str) -> Path:
    """Histories of ``y_names`` (truth states) over ``x_name`` (a truth state, or "t"), per case."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(y_names), figsize=(6 * len(y_names), 4.2), squeeze=False)
    for case in cases:
        res = case.result
        names = list(res.truth_state_names)
        xs = res.t_ns / 1e9 if x_name == "t" else res.truth_state[:, names.index(x_name)]
        label = ", ".join(f"{k} = {v:g}" for k, v in case.inputs.items())
        for ax, y in zip(axes[0], y_names):
            ys = res.truth_state[:, names.index(y)]
            if y in ("gamma", "alpha"):
                ys = np.degrees(ys)
            ax.plot(xs, ys, label=label)
    units = dict(zip(cases[0].result.truth_state_names, cases[0].result.truth_state_units))
    for ax, y in zip(axes[0], y_names):
        unit = "deg" if y in ("gamma", "alpha") else units.get(y, "")
        ax.set_ylabel(f"{y} [{unit}]" if unit else y)
        ax.set_xlabel(f"{x_name} [{units.get(x_name, 's')}]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

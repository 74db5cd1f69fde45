"""Figure sets that match the seed's own figures, drawn from several logs of one scenario.

Logs are grouped into *cases* by their configuration with the controller left out, so θ-D and
FSDRE runs of the same case share axes, and each case gets a column titled with the keys that
tell the cases apart (``x0 = [10.0, 10.0]``, ``horizon = 0.6T``):

* ``benchmark2d``: x1, x2, u1 and u2 over time, one column per case (the seed's Figures
  2.1–2.16: Cases I–III, θ-D against SDRE);
* ``j2formation``: the deputy's position error about its reference, ‖ρ − ρ_d‖ in m on a log
  axis, over time, one column per horizon (the seed's Figures 4.27–4.29). ρ is the measured
  LVLH position of the sensor frame (the truth's when the sensor is noise-free) and ρ_d the
  plant's PCO reference at the same time; the last point is the truth's error at tf, from the
  run's outcome (no sensor frame is taken at tf).
"""

from __future__ import annotations

import json
from typing import Iterator

import numpy as np

from replay.log_reader import RunLog
from replay.series import aligned_series

def _config(log: RunLog) -> dict:
    try:
        return json.loads(log.run.get("config", "{}"))
    except ValueError:
        return {}


def cases(logs: list[RunLog]) -> list[tuple[str, list[RunLog]]]:
    """(case title, its logs) in first-seen order: logs whose configurations differ only in the
    controller are one case; the title names the keys in which the cases differ."""
    keyed: dict[str, list[RunLog]] = {}
    configs: dict[str, dict] = {}
    for log in logs:
        config = {k: v for k, v in _config(log).items() if k != "controller"}
        key = json.dumps(config, sort_keys=True)
        keyed.setdefault(key, []).append(log)
        configs[key] = config
    differing = sorted({k for c in configs.values() for k in c
                        if len({json.dumps(other.get(k), sort_keys=True)
                                for other in configs.values()}) > 1})
    titled = []
    for number, (key, members) in enumerate(keyed.items(), start=1):
        words = [f"{k} = {configs[key].get(k)}" for k in differing]
        titled.append((", ".join(words) if words else f"case {number}", members))
    return titled


def _law(log: RunLog) -> str:
    return log.run.get("controller", "?")


def figure_sets(logs: list[RunLog], plt) -> Iterator[tuple[object, str]]:
    """Every seed figure set the logs make: (figure, file stem)."""
    by_scenario: dict[str, list[RunLog]] = {}
    for log in logs:
        by_scenario.setdefault(log.run.get("scenario", ""), []).append(log)
    if by_scenario.get("benchmark2d"):
        yield benchmark2d_cases(by_scenario["benchmark2d"], plt), "seed_benchmark2d_cases"
    if by_scenario.get("j2formation"):
        yield j2_position_error(by_scenario["j2formation"], plt), "seed_j2formation_position_error"


def benchmark2d_cases(logs: list[RunLog], plt):
    """x1, x2 (state units) and u1, u2 (control units) over time: a column per case, each
    controller a line."""
    groups = cases(logs)
    rows = (("x1", "state"), ("x2", "state"), ("u1", "command"), ("u2", "command"))
    fig, axes = plt.subplots(len(rows), len(groups), figsize=(4.2 * len(groups), 9),
                             sharex="col", squeeze=False)
    for col, (title, members) in enumerate(groups):
        for log in members:
            t, states, commands = aligned_series(log)
            for row, (name, kind) in enumerate(rows):
                values = (states if kind == "state" else commands).get(name)
                if values is not None:
                    axes[row, col].plot(t, values, lw=1.1, label=_law(log))
        axes[0, col].set_title(title, fontsize=9)
        axes[-1, col].set_xlabel("time [s]")
        for row, (name, _) in enumerate(rows):
            axes[row, col].set_ylabel(name)
            axes[row, col].grid(alpha=0.3)
        axes[0, col].legend(fontsize=7)
    fig.suptitle("2-D benchmark: state and control responses by case (seed Figures 2.1–2.16)")
    return fig


def _position_error_m(log: RunLog, plant) -> tuple[np.ndarray, np.ndarray]:
    """(t s, ‖ρ − ρ_d‖ m) of every sensor frame of a J2 log, in cycle order."""
    frames = sorted(log.messages.get("/fsw/sensor", []), key=lambda m: m["cycle"])
    t = np.array([m["t_ns"] for m in frames], dtype=float) / 1e9
    rho = np.array([[m["x"][k] for k in ("rho_x", "rho_y", "rho_z")] for m in frames], dtype=float)
    ref = np.array([plant.reference(ti)[:3] for ti in t]).reshape(-1, 3)
    err = np.linalg.norm(rho - ref, axis=1) * 1e3
    for outcome in log.messages.get("/sim/outcome", []):     # the truth's error at tf
        tracking = outcome.get("summary", {}).get("tracking") or {}
        if "position_error_m" in tracking and "t_s" in tracking:
            t = np.append(t, tracking["t_s"])
            err = np.append(err, tracking["position_error_m"])
    return t, err


def j2_position_error(logs: list[RunLog], plt):
    """‖ρ − ρ_d‖ (m, log scale) over time: a column per horizon, each controller a line (the
    reference from the log's plant, rebuilt from its recorded configuration)."""
    groups = cases(logs)
    fig, axes = plt.subplots(1, len(groups), figsize=(4.8 * len(groups), 4), squeeze=False)
    for col, (title, members) in enumerate(groups):
        ax = axes[0, col]
        for log in members:
            t, err = _position_error_m(log, _plant_of(log))
            ax.plot(t, np.where(err > 0.0, err, np.nan), lw=1.1, label=_law(log))
        ax.set(yscale="log", xlabel="time [s]", ylabel="position error ‖ρ − ρ_d‖ [m]",
               title=title)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.suptitle("J2 formation: position error about the reference (seed Figures 4.27–4.29)")
    return fig


def _plant_of(log: RunLog):
    from replay.log_scenario import scenario_of

    return scenario_of(log).plant

"""``thetad plot LOG [LOG2 ...] --out DIR``: PNG figures like the seed's, headless (Agg).

Per log: truth states and commands over time, one axis each with its name and unit (the RLV
also altitude, flight-path angle, angle of attack and its rate command over downrange, as the
seed's Figures 3.2–3.5; orbits: both bodies in 3-D), each θ-D term's
share of the command, the control-step time, and for a run flown on an estimator each state's
estimation error inside its ±3σ band. With several logs of the same plant: one
figure with every run overlaid on the same axes (``overlay_states_commands.png``, e.g. θ-D and
FSDRE), and the differences of commands and states against the first; the seed's figure sets
across runs of one scenario (:mod:`replay.figure_sets`: the 2-D benchmark's Cases I–III side by
side, the J2 formation's position error for each horizon). Every series is aligned by cycle: a
cut log plots the cycles it holds.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from replay.log_reader import RunLog
from replay.series import aligned_series


def _series(log: RunLog, topic: str, field: str,
            vehicle: str | None = None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    rows = sorted((m for m in log.messages.get(topic, []) if m.get("vehicle") == vehicle),
                  key=lambda m: m["cycle"])
    t = np.array([m["t_ns"] for m in rows], dtype=float) / 1e9
    names = list(rows[0][field]) if rows else []
    return t, {n: np.array([np.nan if m[field][n] is None else m[field][n] for m in rows]) for n in names}


def _label(log: RunLog) -> str:
    run = log.run
    return f"{run.get('scenario', '?')} / {run.get('controller', '?')}"


def plot_logs(logs: list[RunLog], out_dir: Path) -> list[Path]:
    """Write the figures; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    def save(fig, name: str) -> None:
        path = out_dir / name
        fig.tight_layout()
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)

    for i, log in enumerate(logs):
        tag = f"{i}_{log.run.get('scenario', 'run')}_{log.run.get('controller', '')}"
        for fig, name in _log_figures(log, plt):
            save(fig, f"{tag}_{name}.png")
    for fig, name in _figures_across_logs(logs, plt):
        save(fig, f"{name}.png")
    return written


def _log_figures(log: RunLog, plt):
    """(figure, name) of each of one log's own figures: a formation's (:func:`_consensus_figures`),
    else the trajectory over downrange (RLV), the orbits (a chief and a deputy), the states and
    commands, the θ-D terms' shares (a law of several terms) and the control-step time."""
    label = _label(log)
    vehicles = _vehicles(log)
    if vehicles:
        yield from _consensus_figures(log, vehicles, label, plt)
        return
    t, states, commands = aligned_series(log)
    if "X" in states and "h" in states:                     # RLV: the seed's Figures 3.2–3.5
        yield _trajectory_figure(states, commands, label, plt), "trajectory"
    if "chief_rx" in states:                                # orbits in 3-D (ECI, km)
        yield _orbits_figure(states, label, plt), "orbits"
    fig = states_commands_figure([log], plt)
    if fig is not None:
        yield fig, "states_commands"
    rows = sorted(log.messages.get("/fsw/terms", []), key=lambda m: m["cycle"])
    if rows and len(rows[0]["contributions"]) > 1:
        yield _terms_figure(t, rows, label, plt), "terms"
    timing = sorted(log.messages.get("/fsw/timing", []), key=lambda m: m["cycle"])
    if timing:
        yield _timing_figure(timing, label, plt), "timing"
    if log.messages.get("/fsw/estimate"):
        fig = _estimate_figure(log, label, plt)
        if fig is not None:
            yield fig, "estimate"
        fig = _consistency_figure(log, label, plt)
        if fig is not None:
            yield fig, "consistency"


def _estimate_figure(log: RunLog, label: str, plt):
    """Per state the estimator's error x̂ − x against the truth, inside its ±3σ band, with the
    frame's own error y − x faint behind it (None when the truth holds none of the states)."""
    t, x_hat = _series(log, "/fsw/estimate", "x")
    _, sigma = _series(log, "/fsw/estimate", "sigma")
    t_truth, truth = _series(log, "/truth/state", "state")
    t_frame, measured = _series(log, "/fsw/sensor", "x")
    names = [n for n in x_hat if n in truth]
    n = min(len(t), len(t_truth), len(t_frame))
    if not names or n == 0:
        return None
    units = _units(log).get("state", {})
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 2.2 * len(names) + 0.6), sharex=True,
                             squeeze=False)
    for ax, name in zip(axes[:, 0], names):
        band = 3.0 * sigma[name][:n]
        ax.fill_between(t[:n], -band, band, color="tab:blue", alpha=0.15, lw=0, label="±3σ")
        if name in measured:
            ax.plot(t[:n], measured[name][:n] - truth[name][:n], ".", ms=1, color="0.6",
                    label="frame − truth")
        ax.plot(t[:n], x_hat[name][:n] - truth[name][:n], lw=0.8, color="tab:blue",
                label="estimate − truth")
        unit = units.get(name, "")
        ax.set_ylabel(f"{name}" + (f" [{unit}]" if unit else ""))
    axes[0, 0].legend(loc="upper right", fontsize=7, ncol=3)
    axes[0, 0].set_title(f"{label}: estimation error with its ±3σ band")
    axes[-1, 0].set_xlabel("t [s]")
    return fig


def _consistency_figure(log: RunLog, label: str, plt):
    """The estimator's consistency: each cycle's NEES (x − x̂)ᵀP⁻¹(x − x̂) over the states the
    truth holds (P's block of them) against the two-sided 95 % band of χ²(n), its running mean
    against the band of χ²(k·n)/k, and the innovations (None without estimates or truth)."""
    from scipy import stats

    rows = sorted((m for m in log.messages.get("/fsw/estimate", []) if m.get("vehicle") is None),
                  key=lambda m: m["cycle"])
    t_truth, truth = _series(log, "/truth/state", "state")
    if not rows or not len(t_truth):
        return None
    names = [n for n in rows[0]["x"] if n in truth]
    if not names:
        return None
    order = list(rows[0]["x"])
    idx = [order.index(n) for n in names]
    k = min(len(rows), len(t_truth))
    t = np.array([m["t_ns"] for m in rows[:k]], dtype=float) / 1e9
    nees = np.full(k, np.nan)
    for i, m in enumerate(rows[:k]):
        e = np.array([np.nan if m["x"][n] is None else m["x"][n] - truth[n][i] for n in names])
        P = np.asarray(m["P"], dtype=float)[np.ix_(idx, idx)]
        if not np.all(np.isfinite(e)):
            continue
        try:
            nees[i] = float(e @ np.linalg.solve(P, e))
        except np.linalg.LinAlgError:
            pass
    dof = len(names)
    fig, (ax0, ax1) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    ax0.semilogy(t, nees, ".", ms=1.5, color="0.5", label="NEES each cycle")
    lo, hi = stats.chi2.ppf(0.025, dof), stats.chi2.ppf(0.975, dof)
    ax0.axhspan(lo, hi, color="tab:green", alpha=0.12, lw=0, label=f"95 % band, χ²({dof})")
    count = np.cumsum(np.isfinite(nees))
    running = np.nancumsum(nees) / np.maximum(count, 1)
    ax0.semilogy(t, running, color="tab:blue", lw=1.0, label="running mean")
    band_k = np.maximum(count, 1)
    ax0.fill_between(t, stats.chi2.ppf(0.025, band_k * dof) / band_k,
                     stats.chi2.ppf(0.975, band_k * dof) / band_k, color="tab:blue", alpha=0.15,
                     lw=0, label="its 95 % band")
    ax0.set_ylabel("NEES")
    ax0.legend(loc="upper right", fontsize=7, ncol=2)
    ax0.set_title(f"{label}: estimator consistency")
    units = _units(log).get("state", {})
    innov = {n: np.array([np.nan if m["innovation"].get(n) is None else m["innovation"][n]
                          for m in rows[:k]]) for n in rows[0]["innovation"]}
    for name, values in innov.items():
        if np.isfinite(values).any():
            scale = np.nanmax(np.abs(values)) or 1.0
            unit = units.get(name, "")
            ax1.plot(t, values / scale, lw=0.6,
                     label=f"{name} (÷ {scale:.3g}{' ' + unit if unit else ''})")
    ax1.set_ylabel("innovation y − Hx̂⁻ (scaled)")
    ax1.set_xlabel("t [s]")
    ax1.legend(loc="upper right", fontsize=7, ncol=2)
    return fig


def _trajectory_figure(states: dict[str, np.ndarray], commands: dict[str, np.ndarray],
                       label: str, plt):
    """The RLV over downrange X (ft), as the seed's Figures 3.2–3.5: altitude h (ft), flight-path
    angle γ and angle of attack α (deg), and the α rate command (deg/s) when there is one."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    x_ft = states["X"]
    panels = [(axes[0, 0], states["h"], "altitude h [ft]"),
              (axes[0, 1], np.degrees(states["gamma"]), "flight-path angle γ [deg]"),
              (axes[1, 0], np.degrees(states["alpha"]), "angle of attack α [deg]")]
    if commands:
        rate = next(iter(commands.values()))
        panels.append((axes[1, 1], np.degrees(rate), "α rate command [deg/s]"))
    for ax, values, ylabel in panels:
        ax.plot(x_ft, values, label=label)
        ax.set(ylabel=ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for ax in axes[1]:
        ax.set_xlabel("downrange X [ft]")
    fig.suptitle(f"{label}: over downrange")
    return fig


def _orbits_figure(states: dict[str, np.ndarray], label: str, plt):
    """The chief's and the deputy's orbits in 3-D (ECI, km)."""
    fig = plt.figure(figsize=(6, 6))
    ax = fig.add_subplot(projection="3d")
    for body in ("chief", "deputy"):
        ax.plot(states[f"{body}_rx"], states[f"{body}_ry"], states[f"{body}_rz"],
                label=body)
    ax.set(xlabel="X [km]", ylabel="Y [km]", zlabel="Z [km]", title=f"{label}: ECI orbits")
    ax.legend()
    return fig


def _terms_figure(t: np.ndarray, rows: list[dict], label: str, plt):
    """Each θ-D term's share of the first command (control units) over the simulation time
    ``t`` (s), from the cycles' ``/fsw/terms`` messages."""
    contrib = np.array([m["contributions"] for m in rows], dtype=float)   # (K, terms, m)
    fig, ax = plt.subplots(figsize=(9, 4))
    for n in range(contrib.shape[1]):
        ax.plot(t[: len(contrib)], contrib[:, n, 0], label=f"T{n} share of u[0]")
    ax.set(xlabel="simulation time [s]", ylabel="control units",
           title=f"{label}: θ-D terms' shares of the first command")
    ax.grid(alpha=0.3)
    ax.legend()
    return fig


def _timing_figure(timing: list[dict], label: str, plt):
    """The control-step time (µs, log scale) per cycle, and the first cycle's budget."""
    fig, ax = plt.subplots(figsize=(9, 3.5))
    ax.plot([m["step_ns"] / 1e3 for m in timing], lw=0.6, label="control step")
    ax.axhline(timing[0]["budget_ns"] / 1e3, color="r", ls="--", label="budget")
    ax.set(xlabel="cycle", ylabel="µs", yscale="log", title=f"{label}: control-step time")
    ax.legend()
    return fig


def _figures_across_logs(logs: list[RunLog], plt):
    """(figure, name) of each figure across logs: the seed's figure sets
    (:mod:`replay.figure_sets`), every log of the first's plant overlaid, and each later log's
    differences against the first."""
    from replay.figure_sets import figure_sets

    yield from figure_sets([lg for lg in logs if not _vehicles(lg)], plt)
    same_plant = [lg for lg in logs if not _vehicles(lg)
                  and _units(lg) and _units(lg) == _units(logs[0])]
    if len(logs) > 1 and len(same_plant) > 1:
        fig = states_commands_figure(same_plant, plt)
        if fig is not None:
            yield fig, "overlay_states_commands"
    if len(logs) > 1:
        yield from _difference_figures(logs, plt)


def _difference_figures(logs: list[RunLog], plt):
    """(figure, ``diff_<j>_vs_0``) of each later log of the first's plant (the same commands):
    its commands, then its states, minus the first log's, cycle by cycle."""
    base_t, base_u = _series(logs[0], "/fsw/command", "u")
    _, base_x = _series(logs[0], "/truth/state", "state")
    for j, other in enumerate(logs[1:], start=1):
        _, u = _series(other, "/fsw/command", "u")
        _, x = _series(other, "/truth/state", "state")
        if not u or set(u) != set(base_u):        # a formation's, or different plants:
            continue                              # no one command to subtract
        n = min(len(base_t), *(len(v) for v in u.values()))
        units = _units(logs[0])
        signals = ([("control", name, u[name], base_u[name]) for name in base_u]
                   + [("truth_state", name, x[name], base_x[name]) for name in base_x
                      if name in x])
        title = f"{_label(other)} − {_label(logs[0])}: commands, then states"
        yield _difference_figure(base_t, signals, n, units, title, plt), f"diff_{j}_vs_0"


def _difference_figure(t: np.ndarray, signals: list[tuple], n: int,
                       units: dict[str, dict[str, str]], title: str, plt):
    """One axis per signal (group, name, values, the first log's values), in its own unit (ft,
    ft/s and rad never share an axis): the first ``n`` cycles' difference over the first log's
    time ``t`` (s)."""
    fig, axes = plt.subplots(len(signals), 1, figsize=(9, 1.5 * len(signals) + 1.0),
                             sharex=True, squeeze=False)
    for ax, (group, name, mine, base) in zip(axes[:, 0], signals):
        diff = np.asarray(mine[:n]) - np.asarray(base[:n])
        ax.plot(t[:n], diff, lw=1.0)
        unit = units.get(group, {}).get(name, "")
        ax.set_ylabel(f"Δ{name} [{unit}]" if unit else f"Δ{name}", fontsize=8)
        scale_for_spikes(ax, diff)
        ax.grid(alpha=0.3)
    axes[0, 0].set_title(title)
    axes[-1, 0].set_xlabel("simulation time [s]")
    return fig


#: A signal whose peak is this many times its 95th percentile (the RLV's α̇ at the pull-up) is
#: drawn on a symmetric-log axis, linear up to that percentile: a linear one would flatten the
#: rest of the run into a line.
SPIKE_RATIO = 20.0


def scale_for_spikes(ax, values) -> None:
    """A symmetric-log y axis for a signal with a spike (:data:`SPIKE_RATIO`), else linear."""
    v = np.abs(np.asarray(values, dtype=float))
    v = v[np.isfinite(v)]
    if v.size < 10:
        return
    typical = float(np.percentile(v, 95))
    if typical > 0 and float(v.max()) > SPIKE_RATIO * typical:
        ax.set_yscale("symlog", linthresh=typical)


def _units(log: RunLog) -> dict[str, dict[str, str]]:
    """The log's units (``run.units``: truth_state, control, state name → unit), or {}."""
    try:
        return json.loads(log.run.get("units", "{}"))
    except ValueError:
        return {}


def states_commands_figure(logs: list[RunLog], plt):
    """One axis per truth state and per command, named with their units, every log overlaid
    (its label in the legend) on the time axis it shares with the others."""
    series = [(log, *aligned_series(log)) for log in logs]
    state_names = list(series[0][2])
    command_names = list(series[0][3])
    units = _units(logs[0])
    rows = len(state_names) + len(command_names)
    if rows == 0:                          # a log cut before its first whole cycle
        return None
    fig, axes = plt.subplots(rows, 1, figsize=(9, 1.6 * rows + 1.0), sharex=True, squeeze=False)
    for i, name in enumerate(state_names + command_names):
        ax = axes[i, 0]
        is_state = i < len(state_names)
        unit = units.get("truth_state" if is_state else "control", {}).get(name, "")
        for log, t, states, commands in series:
            values = (states if is_state else commands).get(name)
            if values is not None:
                ax.plot(t, values, lw=1.0, label=_label(log))
                scale_for_spikes(ax, values)
        ax.set_ylabel(f"{name} [{unit}]" if unit else name, fontsize=8)
        ax.grid(alpha=0.3)
    axes[0, 0].set_title(" vs ".join(_label(lg) for lg in logs) + ": states and commands")
    if len(logs) > 1:
        axes[0, 0].legend(fontsize=7)
    axes[-1, 0].set_xlabel("simulation time [s]")
    return fig


def _vehicles(log: RunLog) -> list[str]:
    """Vehicle names of a multi-vehicle log, leader first (empty for single-vehicle logs)."""
    names = list(dict.fromkeys(m["vehicle"] for m in log.messages.get("/truth/state", [])
                               if "vehicle" in m))
    return sorted(names, key=lambda v: (v != "leader", names.index(v)))


def _consensus_figures(log: RunLog, vehicles: list[str], label: str, plt):
    """The seed's Figures 4.2–4.4 kind: trajectories in the orbital plane, each follower's
    distance to the leader over time (log scale), commands, and the control-step time."""
    states = {v: _series(log, "/truth/state", "state", v) for v in vehicles}
    names = list(states[vehicles[0]][1])
    px, py, pz = names[:3]
    fig, ax = plt.subplots(figsize=(6.5, 6))
    for v in vehicles:
        ax.plot(states[v][1][px], states[v][1][py], label=v, lw=1.6 if v == "leader" else 1.0)
    ax.set(xlabel=f"{px} [length units]", ylabel=f"{py} [length units]", aspect="equal",
           title=f"{label}: trajectories")
    ax.grid(alpha=0.3)
    ax.legend()
    yield fig, "trajectories"
    fig, ax = plt.subplots(figsize=(9, 4))
    t0, lead = states["leader"]
    for v in vehicles[1:]:
        t, s = states[v]
        n = min(len(t), len(t0))
        dist = np.sqrt(sum((s[c][:n] - lead[c][:n]) ** 2 for c in (px, py, pz)))
        ax.plot(t[:n], dist, label=v)
    ax.set(xlabel="time [time units]", ylabel="|r_i − r_leader| [length units]", yscale="log",
           title=f"{label}: docking error")
    ax.grid(alpha=0.3)
    ax.legend()
    yield fig, "docking_error"
    fig, axes = plt.subplots(len(vehicles) - 1, 1, figsize=(9, 2.6 * (len(vehicles) - 1)),
                             sharex=True, squeeze=False)
    for ax, v in zip(axes[:, 0], vehicles[1:]):
        t, u = _series(log, "/fsw/command", "u", v)
        for name, values in u.items():
            ax.plot(t, values, label=name)
        ax.set(ylabel="command [control units]", title=f"{v}: commands")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=3)
    axes[-1, 0].set(xlabel="time [time units]")
    yield fig, "commands"
    fig, ax = plt.subplots(figsize=(9, 3.5))
    for v in vehicles[1:]:
        timing = sorted((m for m in log.messages.get("/fsw/timing", []) if m.get("vehicle") == v),
                        key=lambda m: m["cycle"])
        ax.plot([m["step_ns"] / 1e3 for m in timing], lw=0.6, label=v)
    ax.set(xlabel="cycle", ylabel="µs", yscale="log", title=f"{label}: control-step time")
    ax.grid(alpha=0.3)
    ax.legend()
    yield fig, "timing"

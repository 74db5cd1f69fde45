"""Run summaries: one JSON-ready dict per run (a public interface: keys are added, never
renamed), and their human-readable tables. Single-vehicle runs (:func:`summarize`), formations
(:func:`summarize_consensus`) and HIL truth sides (:func:`summarize_hil`) share the common keys
through the helpers here.""" 

from __future__ import annotations

from collections import Counter
from typing import TYPE_CHECKING, Any

import numpy as np

from sim.engine.run import RunResult

if TYPE_CHECKING:
    from config.scenario import Scenario
    from sim.engine.formation_run import ConsensusResult
    from sim.engine.hil import HilRun
from sim.truth.outcomes import outcome_of

#: The summary lists every (throttled) slip event and at most this many degraded-cycle events
#: (all are counted in ``timing``; the cycle log has every one).
MAX_DEGRADED_EVENTS_IN_SUMMARY = 200


def _header(scenario: "Scenario", cycles: int, dt_s: float) -> dict[str, Any]:
    """The keys every summary starts with."""
    return {"scenario": scenario.cfg.scenario, "controller": scenario.cfg.controller,
            "n_terms": int(scenario.cfg.n_terms), "cycles": int(cycles), "dt": dt_s}


def _step_timing(step_us: np.ndarray) -> dict[str, float]:
    """``median_us``, ``p99_us``, ``max_us`` of control-step times (µs)."""
    return {"median_us": float(np.median(step_us)), "p99_us": float(np.percentile(step_us, 99)),
            "max_us": float(np.max(step_us))}


def _fault_keys(faults: list[dict], events: list[tuple[int, int, str]]) -> dict[str, Any]:
    """``faults`` (the windows) and ``fault_events`` (each opening and closing)."""
    return {"faults": faults,
            "fault_events": [{"cycle": c, "t": t / 1e9, "detail": d} for c, t, d in events]}



def _paths(scenario: "Scenario", truth_path: str, tick_path: str | None = None,
           tick_reason: str | None = None) -> dict[str, str]:
    """Which code paths ran: ``truth`` ("numba": compiled, "numpy": the readable reference),
    the θ-D ``law`` kernel, the flight ``model`` (the plant's compiled model or its numpy
    methods), ``sdc`` (A(x), B(x) evaluated inside the law's compiled step, "numba", or by
    calls of the plant's methods, "numpy": :func:`config.assembly.sdc_path`) and ``tick``
    (the executive's compiled tick, "numba", or its groups' tasks, "numpy"; absent where the
    flight software ran in another process), with ``tick_reason``, why the readable tick ran,
    when it did and a reason is known."""
    from config.assembly import sdc_path

    paths = {"truth": truth_path, "law": scenario.cfg.kernel,
             "model": scenario.plant.model_kernel, "sdc": sdc_path(scenario)}
    if tick_path is not None:
        paths["tick"] = tick_path
        if tick_path == "numpy" and tick_reason:
            paths["tick_reason"] = tick_reason
    return paths


def _estimation_text(estimation: dict[str, Any], plant) -> str:
    """``ekf: RMS error v 0.087 ft/s, … ; NEES 1.78 (95 % band 3.90–4.10)``."""
    units = {} if plant is None else dict(zip(plant.state_names, plant.state_units))
    errors = ", ".join(f"{name} {value:.3g} {units.get(name, '')}".rstrip()
                       for name, value in estimation["rms_error"].items())
    low, high = estimation["nees_band_95"]
    used = estimation["frames_used"], estimation["cycles"]
    return (f"{estimation['estimator']}: RMS error {errors}; mean NEES "
            f"{estimation['nees_mean']:.3g} (95 % band {low:.3g}–{high:.3g}); frames used "
            f"{used[0]} of {used[1]}")


def _paths_text(paths: dict[str, str]) -> str:
    """``truth numba, law numba, ...``, with why the readable tick ran after its path."""
    why = paths.get("tick_reason")
    return ", ".join(f"{k} {v}" + (f" ({why})" if k == "tick" and why else "")
                     for k, v in paths.items() if k != "tick_reason")


def _grid_text(summary: dict[str, Any]) -> str:
    """The horizon in the gain table's independent variable: ``tf = 4 s``, or for a plant
    scheduled on another variable ``X_f = 20000 ft, a gain row every 20 ft``."""
    g = summary.get("grid", {"variable": "t", "unit": "s", "horizon": summary["tf"]})
    if g["variable"] == "t":
        return f"tf = {g['horizon']:g} s"
    return (f"{g['variable']}_f = {g['horizon']:g} {g['unit']}, a gain row every "
            f"{g['step']:g} {g['unit']}")


def products_of(summary: dict[str, Any]) -> list[tuple[str, str]]:
    """(what, path) of every file the run wrote: the gain table, the MCAP log, the recording,
    the MAVLink .tlog."""
    out = []
    if summary.get("gain_table", {}).get("path"):
        out.append(("gain table file", summary["gain_table"]["path"]))
    log = summary.get("log", {})
    if log.get("path"):
        writer = {"process": ", by the log-writer process",
                  "inline": ", written inline"}.get(log.get("writer"), "")
        out.append(("MCAP log", f"{log['path']} ({log['messages']} messages, "
                                f"{log['bytes'] / 1e6:.3g} MB{writer})"))
    if summary.get("rrd", {}).get("path"):
        every = summary["rrd"].get("every", 1)
        out.append(("Rerun recording", summary["rrd"]["path"] + (
            f" (1 cycle in {every}; the MCAP log has all)" if every > 1 else "")))
    mav = log.get("mavlink")
    if mav and str(mav.get("target", "")).startswith("tlog:"):
        out.append(("MAVLink tlog", f"{mav['target'][5:]} ({mav['frames']} frames)"))
    return out


def warnings_of(summary: dict[str, Any]) -> list[str]:
    """What a user must not miss: rows a live stream or a UDP output dropped, a stream that
    never reached its viewer."""
    out = []
    log = summary.get("log", {})
    live = log.get("rerun_live")
    if live:
        if live.get("error"):
            out.append(f"live stream to {live.get('url')}: {live['error']}")
        if live.get("dropped"):
            out.append(f"live stream dropped {live['dropped']} of {live.get('offered', '?')} rows")
    mav = log.get("mavlink")
    if mav and mav.get("dropped"):
        out.append(f"MAVLink output {mav['target']} dropped {mav['dropped']} of "
                   f"{mav['frames'] + mav['dropped']} frames")
    return out


def _wall_text(timing: dict[str, Any]) -> str:
    """``loop 1.23 s, design 0.05 s`` (design: "booted from a table" when not designed, "the
    design cache's table" when the cache held it)."""
    design = timing.get("design_s")
    if design is None:
        told = "booted from a table"
    elif timing.get("design_cached"):
        told = f"design {design:.3g} s (the design cache's table: nothing designed)"
    else:
        told = f"design {design:.3g} s"
    return f"loop {timing['loop_wall_s']:.3g} s, " + told


def _mode(c) -> dict[str, Any]:
    """One mode change (:class:`fsw.executive.modes.ModeChange`) as the summary lists it."""
    return {"cycle": c.cycle, "t": c.t_ns / 1e9, "from": c.old, "to": c.new, "reason": c.reason}


def _budget_events(result: RunResult) -> list[dict[str, Any]]:
    events = result.budget_events or []
    degraded = [e for e in events if e.kind == "degraded"][:MAX_DEGRADED_EVENTS_IN_SUMMARY]
    kept = sorted([e for e in events if e.kind != "degraded"] + degraded,
                  key=lambda e: (e.cycle, e.kind))
    return [{"cycle": e.cycle, "kind": e.kind, "step_us": e.step_ns / 1e3, "detail": e.detail,
             "suppressed": e.suppressed} for e in kept]


def summarize(result: RunResult) -> dict[str, Any]:
    """Summary of a run.

    Keys: ``scenario``, ``controller``, ``n_terms``, ``cycles``, ``dt`` (s), ``cost`` (J),
    ``cost_terms`` (``terminal``, ``state``, ``control``), ``final_state`` (name → value),
    ``u0`` (first command), ``u_max_abs`` (per control), ``timing`` (``median_us``, ``p99_us``,
    ``max_us`` of the control step alone), ``guard`` (cycles per guard code), ``events``
    (cycles per flight-software event), ``gain_table`` (``hash``, ``unusable_cycles``,
    ``lyap_cond_max``), ``config`` (the resolved scenario).
    """
    sc = result.scenario
    plant = sc.plant
    step_us = result.step_ns.astype(float) / 1e3
    timed = step_us[np.asarray(result.events) == "none"] if len(step_us) else step_us
    if timed.size == 0:
        timed = np.zeros(1)
    x_f = result.x_final if result.x_final is not None else result.x[-1]
    return {
        **_header(sc, result.u.shape[0], result.period_ns / 1e9),
        "terms_evaluated_max": int(result.terms_used.max()) if result.terms_used.size else 0,
        "tf": sc.tf_ns / 1e9,
        "grid": {"variable": plant.schedule[0], "unit": plant.schedule[1],
                 "step": sc.dt_ns / 1e9, "horizon": sc.tf_ns / 1e9,
                 "rows": int(sc.tf_ns // sc.dt_ns)},
        "sim_time_s": float(result.t_ns[-1]) / 1e9,
        "cost": result.cost,
        "cost_terms": {"terminal": result.terminal_cost, "state": result.state_cost,
                       "control": result.control_cost},
        "final_state": {name: float(v) for name, v in zip(plant.state_names, x_f)},
        "final_state_norm": float(np.linalg.norm(x_f)),
        "u0": result.u[0].tolist(),
        "u_max_abs": np.max(np.abs(result.u), axis=0).tolist(),
        "timing": {
            **_step_timing(timed),
            "budget_us": result.budget_ns / 1e3,
            "slips": int(result.budget_counters.slips) if result.budget_counters else 0,
            "degraded_cycles": (int(result.budget_counters.degraded_cycles)
                                if result.budget_counters else 0),
            "slip_events": sum(1 for e in (result.budget_events or []) if e.kind == "slip"),
            "pacing": result.pacing,
            "loop_wall_s": result.loop_wall_s,
            "design_s": result.design_s,
            "design_cached": result.design_cached,
            **result.pacing_stats,
        },
        "modes": [_mode(c) for c in result.mode_changes],
        "truth_substeps": result.truth_substeps,
        "budget_events": _budget_events(result),
        "guard": dict(sorted(Counter(result.guard).items())),
        "events": dict(sorted(Counter(result.events).items())),
        "gain_table": {"hash": result.table_hash, "path": result.gains_path,
                       "unusable_cycles": int(result.table_meta.get("unusable_cycles", 0)),
                       "lyap_cond_max": result.lyap_cond_max,
                       "d_k": result.table_meta.get("d_k"),
                       **_d_terms_keys(result.table_meta)},
        **result.outcome,
        "outcome_kind": result.outcome_kind,
        "paths": _paths(sc, result.truth_path, result.tick_path, result.tick_reason),
        **_fault_keys(result.faults, result.fault_events),
        **({"estimation": result.estimation} if result.estimation else {}),
        "log": result.log,
        "config": sc.values,
    }


def text_width() -> int:
    """Columns the text summaries are laid out in: the terminal's, or 80 when the output is not
    a terminal (a pipe, a file; ``COLUMNS`` overrides both), never fewer than 60."""
    import shutil

    return max(60, shutil.get_terminal_size((80, 24)).columns)


def _duration_us(us: float) -> str:
    """A duration given in µs, in the unit that reads best (``200 us``, ``1 ms``, ``10 s``)."""
    if us >= 1e6:
        return f"{us / 1e6:g} s"
    if us >= 1e3:
        return f"{us / 1e3:g} ms"
    return f"{us:g} us"


def _controls(values, plant) -> str:
    """A command vector with its controls' names and units (``u1 = 0.61 1``), or the bare list
    without a plant."""
    if plant is None:
        return str([float(f"{v:.5g}") for v in values])
    return ", ".join(f"{name} = {v:.5g} {unit}" for name, unit, v in
                     zip(plant.control_names, plant.control_units, values))


def _faults_text(faults: list[dict]) -> str:
    """Each planned fault: its window and the cycles it touched, or that it never fired."""
    parts = []
    for f in faults:
        end = "end" if f["end_s"] is None else f"{f['end_s']:g} s"
        where = f" on {f['vehicle']}" if f.get("vehicle") else ""
        touched = (f"{f['cycles_affected']} cycles" if f["cycles_affected"]
                   else "never active: its window lies outside the run")
        parts.append(f"{f['kind']}{where} {f['start_s']:g} s to {end}: {touched}")
    return "; ".join(parts)


def format_text(summary: dict[str, Any], plant=None) -> str:
    """A readable table of :func:`summarize`'s output (plain text, no colour codes); with the
    run's ``plant``, commands carry their names and units."""
    import io

    from rich.console import Console
    from rich.table import Table

    t = summary["timing"]
    table = Table(title=f"thetad run: {summary['scenario']} / {summary['controller']}",
                  show_header=False, title_justify="left")
    table.add_column("quantity", style="bold")
    table.add_column("value")
    fs = ", ".join(f"{k} = {v:.6g}" for k, v in summary["final_state"].items())
    ct = summary["cost_terms"]
    pacing = t["pacing"]
    if "late_cycles" in t:
        pacing += f" (late cycles {t['late_cycles']}, jitter p99 {t['jitter_p99_us']:.1f} us)"
    if "lockstep_rtt_p99_us" in t:
        pacing += f" (round trip p99 {t['lockstep_rtt_p99_us']:.1f} us)"
    rows = [
        ("terms", str(summary["n_terms"])),
        ("cycles", f"{summary['cycles']} x {summary['dt'] * 1e3:g} ms ({_grid_text(summary)})"),
        ("cost J", f"{summary['cost']:.6g} (terminal {ct['terminal']:.4g}, state {ct['state']:.4g}, "
                   f"control {ct['control']:.4g})"),
        ("final x", f"{fs} (|x| = {summary['final_state_norm']:.3g})"),
        ("u(0)", _controls(summary["u0"], plant)),
        ("max |u|", _controls(summary["u_max_abs"], plant)),
        ("step time", f"median {t['median_us']:.1f} us, p99 {t['p99_us']:.1f} us, "
                      f"max {t['max_us']:.1f} us"),
        ("budget", f"{_duration_us(t['budget_us'])}: {t['slips']} slips, "
                   f"{t['degraded_cycles']} degraded"),
        ("pacing", pacing),
        ("wall time", _wall_text(t)),
        ("code paths", _paths_text(summary["paths"])),
        ("guard", ", ".join(f"{k} {v}" for k, v in summary["guard"].items())),
        ("modes", " -> ".join([summary["modes"][0]["from"]] + [m["to"] for m in summary["modes"]])
         if summary["modes"] else "-"),
        ("gain table", f"{summary['gain_table']['hash'][:16]}, unusable cycles "
                       f"{summary['gain_table']['unusable_cycles']}, max operator cond "
                       f"{summary['gain_table']['lyap_cond_max']:.3g}"),
    ]
    auto = summary["gain_table"].get("d_terms_auto")
    if auto is not None:
        from fsw.analysis.d_terms_auto import describe

        rows.append(("D terms (auto)", describe(auto)))
    outcome_row = outcome_of(summary).text_row(summary)
    if outcome_row is not None:
        rows.insert(4, outcome_row)
    if summary.get("faults"):
        rows.append(("faults", _faults_text(summary["faults"])))
    if summary.get("estimation"):
        rows.append(("estimator", _estimation_text(summary["estimation"], plant)))
    rows += [("WARNING", w) for w in warnings_of(summary)]
    for key, value in rows:
        table.add_row(key, value)
    buf = io.StringIO()
    console = Console(file=buf, width=text_width(), no_color=True, highlight=False)
    console.print(table)
    for name, path in products_of(summary):       # below the table: a path is never wrapped
        console.print(f"{name}: {path}", soft_wrap=True)
    return buf.getvalue().rstrip("\n")


def _d_terms_keys(meta: dict[str, Any]) -> dict[str, Any]:
    """``d_l`` and, for ``d_terms = "auto"``, the design's reasoning (``d_terms_auto``)."""
    out: dict[str, Any] = {}
    if meta.get("d_terms") or "d_terms_auto" in meta:
        out["d_l"] = meta.get("d_l")
    if "d_terms_auto" in meta:
        out["d_terms_auto"] = meta["d_terms_auto"]
    return out


def _summarize_hil_formation(scenario: "Scenario", run: "HilRun") -> dict:
    """A formation's HIL summary: per follower its J, J's parts, docking errors and final state
    (as :func:`summarize_consensus` names them), and the link's statistics."""
    from config.plan import plan_of

    names = list(run.by_vehicle)
    outcome = run.by_vehicle
    return {
        **_header(scenario, run.u.shape[0], plan_of(scenario).clock.period_s),
        "tf": scenario.tf_ns / 1e9, "followers": names,
        "cost": [outcome[n]["cost"] for n in names],
        "cost_terms": [{"terminal": outcome[n]["cost"] - outcome[n]["state_cost"]
                        - outcome[n]["control_cost"], "state": outcome[n]["state_cost"],
                        "control": outcome[n]["control_cost"]} for n in names],
        "cost_docking": [outcome[n]["cost_docking"] for n in names],
        "outcome_kind": "docking",
        "docking": {key: [outcome[n]["docking"][key] for n in names]
                    for key in ("position_error", "velocity_error", "position_error_km")},
        "final_state": {n: dict(zip(scenario.plant.state_names, run.x_final[i + 1].tolist()))
                        for i, n in enumerate(names)},
        "u0": run.u[0].tolist() if run.u.size else [],
        "u_max_abs": np.max(np.abs(run.u), axis=(0, 2)).tolist() if run.u.size else [],
        "paths": _paths(scenario, run.truth_path),
        "hil": run.link_stats(),
        "flight": run.flight,
        "config": scenario.values,
    }


def summarize_consensus(result: "ConsensusResult") -> dict[str, Any]:
    """The JSON summary of a consensus run (common keys as :func:`summarize`)."""
    sc = result.scenario
    plant = sc.plant
    from sim.engine.formation_run import docking_errors

    x_f = result.x[-1]
    pos_err, vel_err = docking_errors(x_f)
    step_us = np.concatenate([np.zeros(0, dtype=np.int64)]
                             + [recs.column("step_ns") for recs in result.records]) / 1e3
    guards = Counter(g for recs in result.records for g in recs.column("guard"))
    return {
        **_header(sc, result.u.shape[0], sc.dt_ns / 1e9),
        "tf": sc.tf_ns / 1e9,
        "followers": list(result.names),
        "cost": result.cost,
        "cost_terms": result.cost_terms,
        "cost_docking": result.cost_docking,
        "outcome_kind": "docking",
        "paths": _paths(sc, result.extra.get("truth_path", "numpy"),
                        result.extra.get("tick_path", "numpy"), result.extra.get("tick_reason")),
        "docking": {"position_error": pos_err, "velocity_error": vel_err,
                    "position_error_km": [e * result.length_km for e in pos_err]},
        "final_state": {name: dict(zip(plant.state_names, x_f[i + 1].tolist()))
                        for i, name in enumerate(result.names)},
        "u0": result.u[0].tolist(),
        "u_max_abs": np.max(np.abs(result.u), axis=(0, 2)).tolist(),
        "timing": {**_step_timing(step_us), "run_wall_s": result.wall_s,
                   "slips": int(result.extra.get("slips", 0)),
                   "budget_us": result.extra.get("budget_us"),
                   "loop_wall_s": result.wall_s,
                   "design_s": result.extra.get("design_s"),
                   "design_cached": result.extra.get("design_cached", False),
                   "pacing": result.extra.get("pacing", "fast")},
        "guard": dict(sorted(guards.items())),
        "gain_table": {"hash": result.table_hash, "path": result.extra.get("gains_path", ""),
                       "unusable_cycles": int(result.table_meta.get("unusable_cycles", 0))},
        **_fault_keys(result.extra.get("faults", []), result.extra.get("fault_events", [])),
        "modes": {name: [_mode(c) for c in changes]
                  for name, changes in result.extra.get("modes", {}).items()},
        "events": dict(sorted(Counter(e for recs in result.records
                                      for e in recs.column("event")).items())),
        "log": result.extra.get("log", {}),
        "config": sc.values,
    }


def format_consensus_text(summary: dict[str, Any], plant=None) -> str:
    """A readable table of :func:`summarize_consensus`'s output."""
    import io

    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"thetad run: {summary['scenario']} / {summary['controller']} "
                        f"({summary['cycles']} cycles x {summary['dt']:g} TU)", title_justify="left")
    units = ({"r": plant.state_units[0], "v": plant.state_units[3], "u": plant.control_units[0]}
             if plant is not None and plant.n >= 4 else {"r": "", "v": "", "u": ""})
    label = lambda name, unit: f"{name} [{unit}]" if unit else name       # noqa: E731
    for col in ("follower", "cost J (eq. 4.6)", "J on docking error",
                label("position error", units["r"]), "position error km",
                label("velocity error", units["v"]), label("max |u|", units["u"])):
        table.add_column(col, justify="right")
    d = summary["docking"]
    for i, name in enumerate(summary["followers"]):
        table.add_row(name, f"{summary['cost'][i]:.6g}", f"{summary['cost_docking'][i]:.6g}",
                      f"{d['position_error'][i]:.3g}", f"{d['position_error_km'][i]:.3g}",
                      f"{d['velocity_error'][i]:.3g}", f"{summary['u_max_abs'][i]:.4g}")
    t = summary["timing"]
    buf = io.StringIO()
    console = Console(file=buf, width=text_width(), no_color=True, highlight=False)
    console.print(table)
    guard = ", ".join(f"{k} {v}" for k, v in summary["guard"].items())
    console.print(f"step time median {t['median_us']:.1f} us, p99 {t['p99_us']:.1f} us; "
                  f"wall time {_wall_text(t)}; guard {guard}")
    for name, path in products_of(summary):
        console.print(f"{name}: {path}", soft_wrap=True)
    for warning in warnings_of(summary):
        console.print(f"WARNING: {warning}")
    return buf.getvalue().rstrip("\n")


def summarize_hil(scenario: "Scenario", run: "HilRun") -> dict:
    """The JSON summary of a HIL run (keys shared with ``thetad run --json`` mean the same; a
    formation's with those of a consensus run's)."""
    from config.plan import plan_of

    plant = scenario.plant
    if run.by_vehicle:
        return _summarize_hil_formation(scenario, run)
    return {
        **_header(scenario, run.u.shape[0], plan_of(scenario).clock.period_s),
        "cost": run.cost,
        "cost_terms": {"terminal": run.terminal_cost, "state": run.state_cost,
                       "control": run.control_cost},
        "final_state": {n: float(v) for n, v in zip(plant.state_names, run.x_final)},
        "final_state_norm": float(np.linalg.norm(run.x_final)),
        "u0": run.u[0].tolist() if run.u.size else [],
        "u_max_abs": np.max(np.abs(run.u), axis=0).tolist() if run.u.size else [],
        **run.outcome,
        "outcome_kind": run.outcome_kind,
        "paths": _paths(scenario, run.truth_path),
        "hil": run.link_stats(),
        "flight": run.flight,
        "config": scenario.values,
    }

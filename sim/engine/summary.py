"""The run summary: one JSON-ready dict (a public interface: keys are added, never renamed)."""

from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np

from sim.engine.run import RunResult

#: The summary lists every (throttled) slip event and at most this many degraded-cycle events
#: (all are counted in ``timing``; the cycle log has every one).
MAX_DEGRADED_EVENTS_IN_SUMMARY = 200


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
        "scenario": sc["scenario"],
        "controller": sc["controller"],
        "n_terms": int(sc["n_terms"]),
        "terms_evaluated_max": int(result.terms_used.max()) if result.terms_used.size else 0,
        "cycles": int(result.u.shape[0]),
        "dt": result.period_ns / 1e9,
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
            "median_us": float(np.median(timed)),
            "p99_us": float(np.percentile(timed, 99)),
            "max_us": float(np.max(timed)),
            "budget_us": result.budget_ns / 1e3,
            "slips": int(result.budget_counters.slips) if result.budget_counters else 0,
            "degraded_cycles": (int(result.budget_counters.degraded_cycles)
                                if result.budget_counters else 0),
            "slip_events": sum(1 for e in (result.budget_events or []) if e.kind == "slip"),
            "pacing": result.pacing,
            "loop_wall_s": result.loop_wall_s,
            **result.pacing_stats,
        },
        "modes": [{"cycle": c.cycle, "t": c.t_ns / 1e9, "from": c.old, "to": c.new,
                   "reason": c.reason} for c in result.mode_changes],
        "truth_substeps": result.truth_substeps,
        "budget_events": _budget_events(result),
        "guard": dict(sorted(Counter(result.guard).items())),
        "events": dict(sorted(Counter(result.events).items())),
        "gain_table": {"hash": result.table_hash,
                       "unusable_cycles": int(result.table_meta.get("unusable_cycles", 0)),
                       "lyap_cond_max": result.lyap_cond_max,
                       "d_k": result.table_meta.get("d_k")},
        **result.outcome,
        "faults": result.faults,
        "fault_events": [{"cycle": c, "t": t / 1e9, "detail": d} for c, t, d in result.fault_events],
        "log": result.log,
        "config": sc.values,
    }


def format_text(summary: dict[str, Any]) -> str:
    """A readable table of :func:`summarize`'s output (plain text, no colour codes)."""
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
        ("cycles", f"{summary['cycles']} x {summary['dt'] * 1e3:g} ms (tf = {summary['tf']:g} s)"),
        ("cost J", f"{summary['cost']:.6g} (terminal {ct['terminal']:.4g}, state {ct['state']:.4g}, "
                   f"control {ct['control']:.4g})"),
        ("final x", f"{fs} (|x| = {summary['final_state_norm']:.3g})"),
        ("u(0)", str([float(f"{v:.5g}") for v in summary["u0"]])),
        ("max |u|", str([float(f"{v:.5g}") for v in summary["u_max_abs"]])),
        ("step time", f"median {t['median_us']:.1f} us, p99 {t['p99_us']:.1f} us, "
                      f"max {t['max_us']:.1f} us"),
        ("budget", f"{t['budget_us']:g} us: {t['slips']} slips, {t['degraded_cycles']} degraded"),
        ("pacing", pacing),
        ("guard", ", ".join(f"{k} {v}" for k, v in summary["guard"].items())),
        ("modes", " -> ".join([summary["modes"][0]["from"]] + [m["to"] for m in summary["modes"]])
         if summary["modes"] else "-"),
        ("gain table", f"{summary['gain_table']['hash'][:16]}, unusable cycles "
                       f"{summary['gain_table']['unusable_cycles']}, max operator cond "
                       f"{summary['gain_table']['lyap_cond_max']:.3g}"),
    ]
    td = summary.get("touchdown")
    if td:
        rows.insert(4, ("touchdown", f"{'OK' if td['ok'] else 'NOT OK'}: h {td['h_ft']:.3g} ft, "
                                     f"gamma {td['gamma_deg']:.3g} deg, sink {td['sink_rate_ftps']:.3g} "
                                     f"ft/s at X = {td['downrange_ft']:.6g} ft, t = {td['time_s']:.2f} s"))
    tr = summary.get("tracking")
    if tr:
        rows.insert(4, ("tracking", f"position error {tr['position_error_m'] * 1e3:.3g} mm, velocity "
                                    f"error {tr['velocity_error_mps']:.3g} m/s at t = {tr['t_s']:g} s"))
    for key, value in rows:
        table.add_row(key, value)
    buf = io.StringIO()
    Console(file=buf, width=110, no_color=True, highlight=False).print(table)
    return buf.getvalue().rstrip("\n")

"""``thetad inspect LOG``: what a log holds, with the same keys as ``thetad run --json`` where
they overlap (``scenario``, ``controller``, ``cycles``, ``dt``, ``timing``, ``cost``,
``touchdown`` / ``tracking``, ``gain_table``, ``config``)."""

from __future__ import annotations

import json
from collections import Counter
from typing import Any

import numpy as np

from replay.log_reader import RunLog


def inspect_log(log: RunLog) -> dict[str, Any]:
    """Summary of a log (works on a recovered, incomplete one too)."""
    run = log.run
    config = json.loads(run["config"]) if "config" in run else {}
    timing = log.messages.get("/fsw/timing", [])
    commands = log.messages.get("/fsw/command", [])
    step_us = np.array([m["step_ns"] for m in timing if m.get("event") == "none"], dtype=float) / 1e3
    events = Counter(m["kind"] for m in log.messages.get("/fsw/events", []))
    cycle_events = Counter(m.get("event", "none") for m in timing)
    times = [m["t_ns"] for msgs in log.messages.values() for m in msgs]
    outcome = (log.messages.get("/sim/outcome") or [{}])[-1].get("summary", {})
    cost_msgs = log.messages.get("/sim/cost", [])
    command_times = sorted({m["t_ns"] for m in commands})
    cycles = len(command_times)
    dt = (command_times[1] - command_times[0]) / 1e9 if cycles > 1 else None
    summary: dict[str, Any] = {
        "log": {"path": str(log.path), "complete": log.complete, "messages": log.count(),
                "recovered_cycles": cycles, "error": log.error or None,
                "ended": log.ending},
        "channels": {topic: {"schema": log.schemas.get(topic, ""), "messages": count}
                     for topic, count in sorted({**{t: len(m) for t, m in log.messages.items()},
                                                 **log.standard}.items())},
        "time_range_ns": [min(times), max(times)] if times else None,
        "scenario": run.get("scenario"),
        "controller": run.get("controller"),
        "cycles": cycles,
        "dt": dt,
        "timing": {
            "median_us": float(np.median(step_us)) if step_us.size else None,
            "p99_us": float(np.percentile(step_us, 99)) if step_us.size else None,
            "max_us": float(step_us.max()) if step_us.size else None,
            "slips": sum(1 for m in timing if m["step_ns"] > m["budget_ns"]),
            "degraded_cycles": events.get("degraded", 0),
        },
        "events": dict(sorted(cycle_events.items())),
        "event_log": dict(sorted(events.items())),
        "fault_events": [{"cycle": m["cycle"], "t": m["t_ns"] / 1e9, "detail": m["detail"]}
                         for m in log.messages.get("/fsw/events", []) if m["kind"] == "fault"],
        "gain_table": {"hash": run.get("gain_table_hash"),
                       "grid": json.loads(run["gain_table_grid"]) if "gain_table_grid" in run
                       else None,
                       **_d_terms_of(run)},
        "config": config,
    }
    vehicle_outcomes = {m["vehicle"]: m.get("summary", {})
                        for m in log.messages.get("/sim/outcome", []) if "vehicle" in m}
    if vehicle_outcomes:                      # consensus: the run summary's per-follower lists
        followers = list(vehicle_outcomes)
        summary["followers"] = followers
        summary["cost"] = [vehicle_outcomes[v].get("cost") for v in followers]
        summary["cost_docking"] = [vehicle_outcomes[v].get("cost_docking") for v in followers]
        keys = vehicle_outcomes[followers[0]].get("docking", {})
        summary["docking"] = {k: [vehicle_outcomes[v]["docking"][k] for v in followers]
                              for k in keys}
    elif outcome:
        tables = [key for key, value in outcome.items() if isinstance(value, dict)]
        for key in tables:                  # the scenario's outcome (touchdown, tracking …)
            summary[key] = outcome[key]
        summary["outcome_tables"] = tables
        if "cost" in outcome:               # logs from before the outcome held J: absent
            summary["cost"] = outcome["cost"]
        summary["cost_terms"] = {"terminal": outcome.get("terminal_cost"),
                                 "state": outcome.get("state_cost"),
                                 "control": outcome.get("control_cost")}
        if "final_state" in outcome:
            summary["final_state"] = outcome["final_state"]
    elif cost_msgs:
        summary["cost_terms"] = {"state": cost_msgs[-1]["state"], "control": cost_msgs[-1]["control"]}
    return summary


def format_inspect(summary: dict[str, Any]) -> str:
    """A readable rendering of :func:`inspect_log`."""
    lines = [f"log        {summary['log']['path']} ({_state(summary['log'])}, "
             f"{_count(summary['log']['messages'], 'message')}, "
             f"{_count(summary['cycles'], 'cycle')})",
             f"run        {summary['scenario']} / {summary['controller']}, gain table "
             f"{(summary['gain_table']['hash'] or '?')[:16]}" + _grid(summary['gain_table'])]
    for topic, info in summary["channels"].items():
        lines.append(f"  {topic:<14} {info['schema']:<25} {info['messages']:>7} "
                     f"message{'' if info['messages'] == 1 else 's'}")
    auto = summary["gain_table"].get("d_terms_auto")
    if auto is not None:
        from fsw.analysis.d_terms_auto import describe

        lines.append(f"D terms    auto: {describe(auto)}")
    t = summary["timing"]
    if t["median_us"] is not None:
        lines.append(f"step time  median {t['median_us']:.1f} us, p99 {t['p99_us']:.1f} us, "
                     f"max {t['max_us']:.1f} us; slips {t['slips']}, degraded {t['degraded_cycles']}")
    for key in summary.get("outcome_tables", []):
        if key in summary:
            lines.append(f"{key:<10} " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                                   for k, v in summary[key].items()
                                                   if not isinstance(v, dict) and v is not None))
    flagged = {k: v for k, v in summary["events"].items() if k != "none"}
    if flagged:
        lines.append("cycles     " + ", ".join(f"{k} {v}" for k, v in flagged.items()))
    for f in summary["fault_events"]:
        lines.append(f"fault      cycle {f['cycle']} (t = {f['t']:.6g} s): {f['detail']}")
    if summary["log"]["error"]:
        lines.append(f"INCOMPLETE: {summary['log']['error']}")
    return "\n".join(lines)


def _state(log: dict[str, Any]) -> str:
    """The log's state in a word or two: complete, a whole file of a run that did not complete
    (interrupted, aborted), or a cut or damaged one (recovered)."""
    ended = log.get("ended") or {}
    if log["complete"]:
        return "complete" if ended else "complete, a log from before end-of-run records"
    if ended.get("status") in ("interrupted", "aborted"):
        return f"INCOMPLETE: the whole file of a run {ended['status']}"
    return "INCOMPLETE: recovered"


def _d_terms_of(run: dict[str, Any]) -> dict[str, Any]:
    """The automatic D-term choice recorded in the logged table's metadata
    (``{"d_terms_auto": …}``), or nothing."""
    try:
        meta = json.loads(run.get("gain_table_meta", "{}"))
    except ValueError:
        return {}
    return {"d_terms_auto": meta["d_terms_auto"]} if "d_terms_auto" in meta else {}


def _grid(table: dict[str, Any]) -> str:
    """", grid X = 0 … 20000 ft, step 20 ft" (logs from before the grid was recorded: "")."""
    g = table.get("grid")
    if not g:
        return ""
    return f", grid {g['variable']} = 0 … {g['end']:g} {g['unit']}, step {g['step']:g} {g['unit']}"


def _count(n: int, noun: str) -> str:
    """``1 message``, ``2 messages``."""
    return f"{n} {noun}" + ("" if n == 1 else "s")

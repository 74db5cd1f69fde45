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
    step_us = _plain_step_times_us(timing)
    events = Counter(m["kind"] for m in log.messages.get("/fsw/events", []))
    cycle_events = Counter(m.get("event", "none") for m in timing)
    times = [m["t_ns"] for msgs in log.messages.values() for m in msgs]
    outcome = (log.messages.get("/sim/outcome") or [{}])[-1].get("summary", {})
    cost_msgs = log.messages.get("/sim/cost", [])
    command_times = sorted({m["t_ns"] for m in log.messages.get("/fsw/command", [])})
    cycles = len(command_times)
    summary: dict[str, Any] = {
        "log": _log_record(log, cycles),
        "channels": _channels(log),
        "time_range_ns": [min(times), max(times)] if times else None,
        "scenario": run.get("scenario"),
        "controller": run.get("controller"),
        "cycles": cycles,
        "dt": _cycle_period_s(command_times),
        "timing": _timing(step_us, timing, events),
        "events": dict(sorted(cycle_events.items())),
        "event_log": dict(sorted(events.items())),
        "fault_events": _fault_events(log),
        "gain_table": _gain_table(run),
        "config": config,
    }
    summary.update(_outcome_keys(log, outcome, cost_msgs))
    return summary


def _plain_step_times_us(timing: list[dict[str, Any]]) -> np.ndarray:
    """The control-step times (µs) of the plain steps (no budget slip, degraded or held step)."""
    return np.array([m["step_ns"] for m in timing if m.get("event") == "none"],
                    dtype=float) / 1e3


def _log_record(log: RunLog, cycles: int) -> dict[str, Any]:
    """The file: its path, whether it is complete, its message count, the cycles recovered from
    it, what damaged it (None: nothing) and its end-of-run record."""
    return {"path": str(log.path), "complete": log.complete, "messages": log.count(),
            "recovered_cycles": cycles, "error": log.error or None, "ended": log.ending}


def _channels(log: RunLog) -> dict[str, dict[str, Any]]:
    """topic → its schema and message count, the standard channels' counts included, by topic."""
    counts = {**{t: len(m) for t, m in log.messages.items()}, **log.standard}
    return {topic: {"schema": log.schemas.get(topic, ""), "messages": count}
            for topic, count in sorted(counts.items())}


def _cycle_period_s(command_times: list[int]) -> float | None:
    """The cycle period (s), from the first two commands' times (ns); None below two cycles."""
    return (command_times[1] - command_times[0]) / 1e9 if len(command_times) > 1 else None


def _timing(step_us: np.ndarray, timing: list[dict[str, Any]], events: Counter) -> dict[str, Any]:
    """The plain steps' median, 99th percentile and largest time (µs; None without any), the
    steps over their budget and the degraded cycles."""
    return {
        "median_us": float(np.median(step_us)) if step_us.size else None,
        "p99_us": float(np.percentile(step_us, 99)) if step_us.size else None,
        "max_us": float(step_us.max()) if step_us.size else None,
        "slips": sum(1 for m in timing if m["step_ns"] > m["budget_ns"]),
        "degraded_cycles": events.get("degraded", 0),
    }


def _fault_events(log: RunLog) -> list[dict[str, Any]]:
    """Each fault event's cycle, time (s) and detail."""
    return [{"cycle": m["cycle"], "t": m["t_ns"] / 1e9, "detail": m["detail"]}
            for m in log.messages.get("/fsw/events", []) if m["kind"] == "fault"]


def _gain_table(run: dict[str, Any]) -> dict[str, Any]:
    """The logged gain table's hash, its grid (None: a log from before the grid was recorded)
    and its automatic D-term choice, if any."""
    grid = json.loads(run["gain_table_grid"]) if "gain_table_grid" in run else None
    return {"hash": run.get("gain_table_hash"), "grid": grid, **_d_terms_of(run)}


def _outcome_keys(log: RunLog, outcome: dict[str, Any],
                  cost_msgs: list[dict[str, Any]]) -> dict[str, Any]:
    """The summary's keys of how the run ended: a formation's per-follower lists, else the
    scenario's outcome, else the last cost message's terms (nothing without any)."""
    vehicle_outcomes = {m["vehicle"]: m.get("summary", {})
                        for m in log.messages.get("/sim/outcome", []) if "vehicle" in m}
    if vehicle_outcomes:
        return _follower_outcomes(vehicle_outcomes)
    if outcome:
        return _run_outcome(outcome)
    if cost_msgs:
        return {"cost_terms": {"state": cost_msgs[-1]["state"],
                               "control": cost_msgs[-1]["control"]}}
    return {}


def _follower_outcomes(vehicle_outcomes: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Consensus: the run summary's per-follower lists (followers, cost, cost_docking, and each
    docking key's values), in the followers' order."""
    followers = list(vehicle_outcomes)
    keys = {"followers": followers,
            "cost": [vehicle_outcomes[v].get("cost") for v in followers],
            "cost_docking": [vehicle_outcomes[v].get("cost_docking") for v in followers]}
    docking = vehicle_outcomes[followers[0]].get("docking", {})
    keys["docking"] = {k: [vehicle_outcomes[v]["docking"][k] for v in followers]
                       for k in docking}
    return keys


def _run_outcome(outcome: dict[str, Any]) -> dict[str, Any]:
    """The scenario's outcome: each of its tables (touchdown, tracking …) and their names, the
    cost J (logs from before the outcome held J: absent), its terms and the final state."""
    tables = [key for key, value in outcome.items()        # (the loop's timing: thetad timing)
              if isinstance(value, dict) and key != "timing"]
    keys = {key: outcome[key] for key in tables}
    keys["outcome_tables"] = tables
    if "cost" in outcome:
        keys["cost"] = outcome["cost"]
    keys["cost_terms"] = {"terminal": outcome.get("terminal_cost"),
                          "state": outcome.get("state_cost"),
                          "control": outcome.get("control_cost")}
    if "final_state" in outcome:
        keys["final_state"] = outcome["final_state"]
    return keys


def format_inspect(summary: dict[str, Any]) -> str:
    """A readable rendering of :func:`inspect_log`."""
    lines = [f"log        {summary['log']['path']} ({_state(summary['log'])}, "
             f"{_count(summary['log']['messages'], 'message')}, "
             f"{_count(summary['cycles'], 'cycle')})",
             f"run        {summary['scenario']} / {summary['controller']}, gain table "
             f"{(summary['gain_table']['hash'] or '?')[:16]}" + _grid(summary['gain_table'])]
    for topic, info in summary["channels"].items():
        lines.append(_channel_line(topic, info))
    auto = summary["gain_table"].get("d_terms_auto")
    if auto is not None:
        from fsw.analysis.d_terms_auto import describe

        lines.append(f"D terms    auto: {describe(auto)}")
    t = summary["timing"]
    if t["median_us"] is not None:
        lines.append(f"step time  median {t['median_us']:.1f} us, p99 {t['p99_us']:.1f} us, "
                     f"max {t['max_us']:.1f} us; slips {t['slips']}, "
                     f"degraded {t['degraded_cycles']}")
    for key in summary.get("outcome_tables", []):
        if key in summary:
            lines.append(_table_line(key, summary[key]))
    flagged = {k: v for k, v in summary["events"].items() if k != "none"}
    if flagged:
        lines.append("cycles     " + ", ".join(f"{k} {v}" for k, v in flagged.items()))
    for f in summary["fault_events"]:
        lines.append(f"fault      cycle {f['cycle']} (t = {f['t']:.6g} s): {f['detail']}")
    if summary["log"]["error"]:
        lines.append(f"INCOMPLETE: {summary['log']['error']}")
    return "\n".join(lines)


def _channel_line(topic: str, info: dict[str, Any]) -> str:
    """A channel's line: its topic, schema and message count."""
    return (f"  {topic:<14} {info['schema']:<25} {info['messages']:>7} "
            f"message{'' if info['messages'] == 1 else 's'}")


def _table_line(key: str, table: dict[str, Any]) -> str:
    """An outcome table's line: its name, then each plain value (floats to 4 significant digits;
    nested tables and None left out)."""
    return f"{key:<10} " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                     for k, v in table.items()
                                     if not isinstance(v, dict) and v is not None)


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

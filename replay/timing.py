"""``thetad timing LOG [LOG...]``: the timing report of runs, from their logs alone.

Per log and vehicle, from ``/fsw/timing`` (each cycle's control-step time and its budget) and
its ``event``: the step time's percentiles against the budget, the slack (budget − step) at its
smallest and 1st percentile, the cycles over budget, and the cycles the budget's policy acted on
(``overrun_hold``: the late command discarded; a degraded plan: fewer terms than configured,
``terms_planned`` below the configuration's ``n_terms``). With the run's ``timing`` outcome
(``/sim/outcome``, in-process runs in realtime or lockstep pacing; a HIL truth's link record),
the loop's start lateness and the link's round trip too. A flight process's log (``hil-fsw
--out``) has no truth and reports its control steps: two logs side by side are the two
processes of one HIL run, or two runs.

Everything here reads the log; nothing is re-run.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from replay.log_reader import LogError, RunLog

#: step-time percentiles reported
PERCENTILES = (50, 90, 99, 99.9)


def _by_vehicle(log: RunLog, topic: str) -> dict[Any, list[dict]]:
    out: dict[Any, list[dict]] = {}
    for m in log.messages.get(topic, []):
        out.setdefault(m.get("vehicle"), []).append(m)
    return out


def _step_report(timing: list[dict], terms: list[dict], n_terms: int) -> dict[str, Any]:
    """One vehicle's control-step figures (µs) from its ``/fsw/timing`` and ``/fsw/terms``."""
    step = np.array([m["step_ns"] for m in timing], dtype=float) / 1e3
    budget = np.array([m["budget_ns"] for m in timing], dtype=float) / 1e3
    slack = budget - step
    events = [m.get("event", "none") for m in timing]
    planned = [m.get("terms_planned") for m in terms]
    return {
        "cycles": int(step.size),
        "budget_us": float(np.median(budget)) if budget.size else None,
        "step_us": {f"p{p:g}": float(np.percentile(step, p)) for p in PERCENTILES}
        | {"max": float(step.max()), "mean": float(step.mean())} if step.size else {},
        "slack_us": {"min": float(slack.min()), "p1": float(np.percentile(slack, 1))}
        if slack.size else {},
        "over_budget": int(np.count_nonzero(step > budget)),
        "overrun_holds": sum(1 for e in events if e == "overrun_hold"),
        "degraded": sum(1 for p in planned if isinstance(p, int) and 0 < p < n_terms),
        "step_hist_us": _histogram(step),
    }


def _histogram(step_us: np.ndarray, bins: int = 40) -> dict[str, list]:
    """Counts of the step times over ``bins`` log-spaced bins (µs)."""
    if not step_us.size or not np.all(np.isfinite(step_us)) or step_us.max() <= 0:
        return {"edges_us": [], "counts": []}
    low = max(float(step_us[step_us > 0].min()), 1e-3)
    edges = np.geomspace(low, float(step_us.max()) * 1.0001, bins + 1)
    counts, _ = np.histogram(step_us, bins=edges)
    return {"edges_us": edges.tolist(), "counts": counts.tolist()}


def timing_report(log: RunLog) -> dict[str, Any]:
    """The timing report of one log (module docstring).

    Raises
    ------
    LogError
        When the log holds no control steps (``/fsw/timing``).
    """
    timing = _by_vehicle(log, "/fsw/timing")
    if not timing:
        raise LogError(f"log '{log.path}': no /fsw/timing channel: no control step to report")
    terms = _by_vehicle(log, "/fsw/terms")
    config = log.run.get("config", "{}")
    try:
        import json

        n_terms = int(json.loads(config).get("n_terms", 1))
    except (ValueError, TypeError, AttributeError):
        n_terms = 1
    vehicles = {("" if v is None else str(v)): _step_report(ms, terms.get(v, []), n_terms)
                for v, ms in timing.items()}
    outcome = (log.messages.get("/sim/outcome") or [{}])[-1].get("summary", {})
    loop = outcome.get("timing") if isinstance(outcome.get("timing"), dict) else {}
    return {"log": str(log.path), "complete": bool(log.complete),
            "process": "truth and flight" if log.messages.get("/truth/state") else "flight",
            "pacing": loop.get("pacing", "fast" if log.messages.get("/truth/state") else None),
            "vehicles": vehicles, "loop": {k: v for k, v in loop.items() if k != "pacing"}}


def format_timing(reports: Sequence[dict[str, Any]], names: Sequence[str]) -> str:
    """The reports as one table, a column per log and vehicle."""
    columns = [(name, vehicle, rep, v) for name, rep in zip(names, reports)
               for vehicle, v in rep["vehicles"].items()]
    heads = [name + (f" {vehicle}" if vehicle else "") for name, vehicle, _, _ in columns]
    rows: list[tuple[str, list[str]]] = []

    def row(label, values):
        rows.append((label, values))

    def fmt(value, spec=".1f"):
        return "-" if value is None else format(value, spec)

    row("process", [rep["process"] for _, _, rep, _ in columns])
    row("pacing", [str(rep["pacing"] or "-") for _, _, rep, _ in columns])
    row("cycles", [str(v["cycles"]) for *_, v in columns])
    row("budget [µs]", [fmt(v["budget_us"]) for *_, v in columns])
    for p in PERCENTILES:
        row(f"step p{p:g} [µs]", [fmt(v["step_us"].get(f"p{p:g}")) for *_, v in columns])
    row("step max [µs]", [fmt(v["step_us"].get("max")) for *_, v in columns])
    row("slack min [µs]", [fmt(v["slack_us"].get("min")) for *_, v in columns])
    row("over budget", [str(v["over_budget"]) for *_, v in columns])
    row("overrun holds", [str(v["overrun_holds"]) for *_, v in columns])
    row("degraded plans", [str(v["degraded"]) for *_, v in columns])
    for key, label in (("late_cycles", "late cycles"), ("lateness_max_us", "lateness max [µs]"),
                       ("jitter_p99_us", "jitter p99 [µs]"), ("rtt_median_us", "round trip p50 [µs]"),
                       ("rtt_p99_us", "round trip p99 [µs]")):
        if any(key in rep["loop"] for _, _, rep, _ in columns):
            row(label, [fmt(rep["loop"].get(key), ".1f" if "us" in key else "d")
                        if rep["loop"].get(key) is not None else "-"
                        for _, _, rep, _ in columns])
    width = max(len(label) for label, _ in rows)
    cells = [max(len(h), *(len(r[1][i]) for r in rows)) for i, h in enumerate(heads)]
    lines = [" " * width + "  " + "  ".join(h.rjust(c) for h, c in zip(heads, cells))]
    for label, values in rows:
        lines.append(label.ljust(width) + "  " + "  ".join(v.rjust(c) for v, c in zip(values, cells)))
    return "\n".join(lines)


def plot_timing(reports: Sequence[dict[str, Any]], names: Sequence[str], path) -> str:
    """The step-time histograms of every log and vehicle on one log axis, the budgets drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8.0, 3.8))
    for name, rep in zip(names, reports):
        for vehicle, v in rep["vehicles"].items():
            hist = v["step_hist_us"]
            if not hist["counts"]:
                continue
            label = name + (f" {vehicle}" if vehicle else "")
            ax.stairs(hist["counts"], hist["edges_us"], label=f"{label}: p99 "
                      f"{v['step_us']['p99']:.0f} µs, max {v['step_us']['max']:.0f} µs")
            if v["budget_us"]:
                ax.axvline(v["budget_us"], ls="--", lw=0.8, color="tab:red")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set(xlabel="control-step time [µs] (dashed: the budget)", ylabel="cycles",
           title="control-step time")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return str(path)

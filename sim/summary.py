"""The run summary: one JSON-ready dict (a public interface: keys are added, never renamed)."""

from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np

from sim.harness import RunResult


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
    x_f = result.x[-1]
    return {
        "scenario": sc["scenario"],
        "controller": sc["controller"],
        "n_terms": int(sc["n_terms"]),
        "terms_evaluated_max": int(result.terms_used.max()) if result.terms_used.size else 0,
        "cycles": int(result.u.shape[0]),
        "dt": sc.dt_ns / 1e9,
        "tf": sc.tf_ns / 1e9,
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
        },
        "guard": dict(sorted(Counter(result.guard).items())),
        "events": dict(sorted(Counter(result.events).items())),
        "gain_table": {"hash": result.table_hash,
                       "unusable_cycles": int(result.table_meta.get("unusable_cycles", 0)),
                       "lyap_cond_max": result.lyap_cond_max,
                       "d_k": result.table_meta.get("d_k")},
        "config": sc.values,
    }


def format_text(summary: dict[str, Any]) -> str:
    """A readable multi-line rendering of :func:`summarize`'s output."""
    t = summary["timing"]
    fs = ", ".join(f"{k} = {v:.6g}" for k, v in summary["final_state"].items())
    lines = [
        f"scenario   {summary['scenario']}  controller {summary['controller']}  "
        f"terms {summary['n_terms']}",
        f"cycles     {summary['cycles']} x {summary['dt'] * 1e3:g} ms (tf = {summary['tf']:g} s)",
        f"cost J     {summary['cost']:.6g}  (terminal {summary['cost_terms']['terminal']:.4g}, "
        f"state {summary['cost_terms']['state']:.4g}, control {summary['cost_terms']['control']:.4g})",
        f"final x    {fs}  (|x| = {summary['final_state_norm']:.3g})",
        f"u(0)       {[float(f'{v:.5g}') for v in summary['u0']]}",
        f"max |u|    {[float(f'{v:.5g}') for v in summary['u_max_abs']]}",
        f"step time  median {t['median_us']:.1f} us, p99 {t['p99_us']:.1f} us, max {t['max_us']:.1f} us"
        f"  (budget {t['budget_us']:g} us: {t['slips']} slips, {t['degraded_cycles']} degraded)",
        f"guard      {summary['guard']}",
        f"gains      {summary['gain_table']['hash'][:16]}  unusable cycles "
        f"{summary['gain_table']['unusable_cycles']}, max operator cond "
        f"{summary['gain_table']['lyap_cond_max']:.3g}",
    ]
    return "\n".join(lines)

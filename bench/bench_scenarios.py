"""Whole-run wall time, θ-D vs FSDRE, for each scenario in one run; per-cycle medians.

For every scenario, both laws run in ``fast`` pacing from the same gain table (designed once,
outside the timing). Printed per law: the run's wall time (truth, sensors and harness included),
the flight software's share (the sum of the measured control-step times), the per-cycle median
and p99 of the control step; and the FSDRE/θ-D ratios of both totals. Issue goal: ≥ 50× (the
seed shows 5–15× on whole runs).

Usage: python bench/bench_scenarios.py [--scenarios benchmark2d,rlv,rlv5,consensus,j2formation]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from fsw.blas import pin_single_thread
from fsw.gains import table as gain_table
from sim.engine.formation_run import run_consensus
from sim.engine.run import design_for, run_scenario
from config.scenario import load_scenario


def _one(name: str, controller: str, gains: Path) -> tuple[float, np.ndarray, int]:
    scenario = load_scenario(name, {"controller": controller})
    t0 = time.perf_counter()
    if scenario["kind"] == "consensus":
        res = run_consensus(scenario, gains, design=False)
        wall = time.perf_counter() - t0
        steps = np.array([r.step_ns for recs in res.records for r in recs])
        return wall, steps, scenario.plant.n
    res = run_scenario(scenario, gains, design=False)
    wall = time.perf_counter() - t0
    return wall, res.step_ns[np.asarray(res.events) == "none"], scenario.plant.n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", default="benchmark2d,rlv,rlv5,consensus,j2formation")
    args = parser.parse_args()
    pin_single_thread()
    print(f"{'scenario':<12} {'n':>2} {'law':<7} {'run wall s':>10} {'fsw total s':>11} "
          f"{'step med us':>11} {'step p99 us':>11}")
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.scenarios.split(","):
            gains = Path(tmp) / f"{name}.npz"
            gain_table.save(design_for(load_scenario(name, {})), gains)
            figures = {}
            for law in ("thetad", "fsdre"):
                wall, steps, n = _one(name, law, gains)
                figures[law] = (wall, steps.sum() / 1e9)
                print(f"{name:<12} {n:>2} {law:<7} {wall:>10.2f} {steps.sum() / 1e9:>11.3f} "
                      f"{np.median(steps) / 1e3:>11.1f} {np.percentile(steps, 99) / 1e3:>11.1f}")
            (w_t, f_t), (w_f, f_f) = figures["thetad"], figures["fsdre"]
            print(f"{name:<12}    FSDRE/theta-D: whole run {w_f / w_t:.1f}x, flight software "
                  f"{f_f / f_t:.1f}x")


if __name__ == "__main__":
    main()

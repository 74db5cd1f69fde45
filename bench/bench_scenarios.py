"""Whole-run loop wall time and in-loop step time, θ-D vs FSDRE, every scenario, in one run.

For every scenario, both laws run in ``fast`` pacing from the same gain table (designed once,
outside the timing), with the MCAP log of every cycle on (as a user runs them). Printed per law:
the cycle loop's wall time (``timing.loop_wall_s``: truth, flight software, logging; design and
start-up excluded), the flight software's share (the sum of the measured control-step times),
the per-cycle median and p99 of the control step, and which truth path ran; then the FSDRE/θ-D
ratios of the loop walls and of the step medians. Targets (issue): loop ≥ 20×, step ≥ 100×
(the seed shows 4.5–14.7× on whole runs). Each figure is the median of ``--repeats`` runs,
the two laws' runs alternated (this machine's speed drifts by tens of percent over minutes);
beside the ratio of the medians, the median of the ratios of each alternated pair (a θ-D run
and the FSDRE run after it: a drift over minutes moves both of a pair alike).

Usage: python bench/bench_scenarios.py [--scenarios benchmark2d,rlv,rlv5,consensus,j2formation]
       [--repeats 3] [--no-log]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from config.scenario import load_scenario
from fsw.runtime.blas import pin_single_thread
from fsw.gains import table as gain_table
from sim.engine.formation_run import run_consensus
from sim.engine.run import design_for, outputs_of, run_scenario


def _one(name: str, controller: str, gains: Path, log: Path | None):
    """(loop wall s, control-step times ns of cycles that ran the law, truth path)."""
    scenario = load_scenario(name, {"controller": controller})
    outputs = outputs_of(log)
    if scenario.cfg.kind == "consensus":
        res = run_consensus(scenario, gains, design=False, outputs=outputs)
        steps = np.concatenate([recs.column("step_ns")[np.asarray(recs.column("event")) == "none"]
                                for recs in res.records])
        return res.wall_s, steps, res.extra["truth_path"]
    res = run_scenario(scenario, gains, design=False, outputs=outputs)
    return res.loop_wall_s, res.step_ns[np.asarray(res.events) == "none"], res.truth_path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", default="benchmark2d,rlv,rlv5,consensus,j2formation")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-log", action="store_true", help="run without the MCAP log")
    args = parser.parse_args()
    pin_single_thread()
    print(f"{'scenario':<12} {'law':<7} {'loop wall s':>11} {'fsw total s':>11} "
          f"{'step med us':>11} {'step p99 us':>11}  truth")
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.scenarios.split(","):
            gains = Path(tmp) / f"{name}.npz"
            gain_table.save(design_for(load_scenario(name, {})), gains)
            log = None if args.no_log else Path(tmp) / f"{name}.mcap"
            figures = {}
            laws = ("thetad", "fsdre")
            by_law = {law: [] for law in laws}
            for _ in range(args.repeats):       # alternated: a drift of the machine hits both
                for law in laws:
                    by_law[law].append(_one(name, law, gains, log))
            for law in laws:
                runs = by_law[law]
                wall = float(np.median([w for w, _, _ in runs]))
                steps = np.concatenate([s for _, s, _ in runs])
                figures[law] = (wall, float(np.median(steps)))
                print(f"{name:<12} {law:<7} {wall:>11.3f} {steps.sum() / 1e9 / args.repeats:>11.3f} "
                      f"{np.median(steps) / 1e3:>11.1f} {np.percentile(steps, 99) / 1e3:>11.1f}  "
                      f"{runs[0][2]}")
            (w_t, s_t), (w_f, s_f) = figures["thetad"], figures["fsdre"]
            pairs = list(zip(by_law["thetad"], by_law["fsdre"]))
            wall_pairs = np.median([f[0] / t[0] for t, f in pairs])
            step_pairs = np.median([np.median(f[1]) / np.median(t[1]) for t, f in pairs])
            print(f"{name:<12} FSDRE/theta-D: loop wall {w_f / w_t:.1f}x, step median "
                  f"{s_f / s_t:.1f}x (median of the {len(pairs)} pairs' ratios: loop wall "
                  f"{wall_pairs:.1f}x, step median {step_pairs:.1f}x)")


if __name__ == "__main__":
    main()

"""Logging overhead: whole-run wall time with and without the MCAP log, in one run.

Runs each scenario ``--repeats`` times with and without logging (alternating), and prints the
median wall times, the overhead ratio (goal ≤ 15 %), the logging's cost per cycle (µs), the file size per 1000 cycles, and the
control step's median in both (it must not include serialization).

Usage: python bench/bench_logging.py [--scenarios benchmark2d,rlv] [--repeats 3]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from fsw.blas import pin_single_thread
from fsw.gains import table as gain_table
from sim.engine.run import design_for, run_scenario
from config.scenario import load_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", default="benchmark2d,rlv,j2formation")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    pin_single_thread()
    print(f"{'scenario':<12} {'cycles':>6} {'wall no log s':>13} {'wall log s':>10} {'overhead':>8} "
          f"{'log us/cyc':>10} {'kB/1000 cyc':>11} {'step med us (no log / log)':>27}")
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.scenarios.split(","):
            scenario = load_scenario(name, {})
            gains = Path(tmp) / f"{name}.npz"
            gain_table.save(design_for(scenario), gains)
            walls = {False: [], True: []}
            steps = {False: [], True: []}
            size = cycles = 0
            for _ in range(args.repeats):
                for log in (False, True):
                    path = Path(tmp) / f"{name}.mcap" if log else None
                    t0 = time.perf_counter()
                    res = run_scenario(scenario, gains, design=False, log_path=path)
                    walls[log].append(time.perf_counter() - t0)
                    steps[log].append(float(np.median(res.step_ns)) / 1e3)
                    cycles = res.u.shape[0]
                    if log:
                        size = path.stat().st_size
            w0, w1 = np.median(walls[False]), np.median(walls[True])
            print(f"{name:<12} {cycles:>6} {w0:>13.2f} {w1:>10.2f} {100 * (w1 / w0 - 1):>7.1f}% "
                  f"{(w1 - w0) / cycles * 1e6:>10.1f} {size / cycles:>11.1f} {np.median(steps[False]):>13.1f} / "
                  f"{np.median(steps[True]):<11.1f}")


if __name__ == "__main__":
    main()

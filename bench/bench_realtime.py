"""Realtime flight loop at 1 kHz for 10⁴ cycles, θ-D and FSDRE under the same budget.

Prints, for each law: slips (control step over budget), degraded cycles, late cycles (cycle
start later than 10 % of the period past its instant), start jitter p99, and control-step median,
p99 and max. Goal (issue): zero slips for θ-D.

Usage: python bench/bench_realtime.py [--cycles N] [--budget-us B] [--rate HZ]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from fsw.runtime.blas import pin_single_thread
from sim.engine.run import run_scenario
from config.scenario import load_scenario
from sim.engine.summary import summarize


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cycles", type=int, default=10_000)
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--budget-us", type=float, default=500.0)
    args = parser.parse_args()
    pin_single_thread()
    dt = 1.0 / args.rate
    tf = args.cycles * dt
    print(f"realtime, {args.rate:g} Hz, {args.cycles} cycles (tf = {tf:g} s), budget "
          f"{args.budget_us:g} us, benchmark2d x0 = [1, -1]")
    print(f"{'law':<8} {'slips':>6} {'degraded':>9} {'late':>6} {'jitter p99 us':>14} "
          f"{'step med us':>12} {'step p99 us':>12} {'step max us':>12}")
    with tempfile.TemporaryDirectory() as tmp:
        for law in ("thetad", "fsdre"):
            scenario = load_scenario("benchmark2d", {
                "controller": law, "pacing": "realtime", "dt": dt, "tf": tf,
                "budget_us": args.budget_us})
            t = summarize(run_scenario(scenario, Path(tmp) / f"{law}.npz"))["timing"]
            print(f"{law:<8} {t['slips']:>6} {t['degraded_cycles']:>9} {t['late_cycles']:>6} "
                  f"{t['jitter_p99_us']:>14.1f} {t['median_us']:>12.1f} {t['p99_us']:>12.1f} "
                  f"{t['max_us']:>12.1f}")


if __name__ == "__main__":
    main()

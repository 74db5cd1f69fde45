"""The discrete θ-D step against the continuous one, in one run (the discrete-law issue's "the
online step costs no more than the continuous one").

For the 2-D benchmark (n = 2, 1 kHz) and the J2 formation (n = 6, 50-s updates, horizon T) the
same law object the flight software builds is stepped on states near the start, for random
rows: continuous θ-D, discrete θ-D (both compiled), and, for scale, the discrete FSDRE. Prints
medians and p99 (µs) and the discrete/continuous ratio of medians. BLAS is pinned to one
thread. A(x), B(x) callbacks are inside the step, as in flight.

Usage: python bench/bench_discrete_step.py [--steps N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from fsw.blas import pin_single_thread
from fsw.laws.factory import make_law
from config.assembly import settings_of
from config.scenario import load_scenario
from sim.engine.run import design_for, initial_state

CASES = {
    "benchmark2d (n = 2, 1 kHz)": ("benchmark2d", {}),
    "j2formation (n = 6, 50 s)": ("j2formation", {"dt": 50.0}),
}


def _median_p99(fn, ks, xs) -> tuple[float, float]:
    out = np.empty(len(ks))
    for i, (k, x) in enumerate(zip(ks, xs)):
        t0 = time.perf_counter_ns()
        fn(int(k), x)
        out[i] = time.perf_counter_ns() - t0
    us = out / 1e3
    return float(np.median(us)), float(np.percentile(us, 99))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=3000)
    args = parser.parse_args()
    print(f"BLAS pools pinned: {pin_single_thread()}; {args.steps} steps per row")
    rng = np.random.default_rng(5)
    print(f"{'case':<28} {'law':<24} {'median us':>10} {'p99 us':>10}")
    for label, (name, extra) in CASES.items():
        medians = {}
        for form, controller in (("continuous", "thetad"), ("discrete", "thetad"),
                                 ("discrete", "fsdre")):
            scenario = load_scenario(name, {**extra, "discrete": form == "discrete",
                                            "controller": controller})
            x0 = initial_state(scenario)                 # J2: sets the chief context
            table = design_for(scenario)
            law = make_law(controller, scenario.plant, table, settings_of(scenario))
            ks = rng.integers(0, table.cycles, args.steps)
            scale = np.maximum(np.abs(x0), 1e-3)
            xs = [x0 + 0.05 * scale * rng.standard_normal(x0.shape) for _ in ks]
            law.step(0, xs[0])                           # compile / warm up
            steps = args.steps if controller == "thetad" else min(args.steps, 500)
            med, p99 = _median_p99(law.step, ks[:steps], xs[:steps])
            key = f"{form} {'θ-D' if controller == 'thetad' else 'FSDRE'}"
            medians[key] = med
            print(f"{label:<28} {key:<24} {med:>10.2f} {p99:>10.2f}")
        ratio = medians["discrete θ-D"] / medians["continuous θ-D"]
        print(f"{label:<28} discrete / continuous θ-D median: {ratio:.2f}x (target ≤ 1)")


if __name__ == "__main__":
    main()

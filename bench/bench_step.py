"""Per-cycle time of the θ-D step and of the FSDRE step, n = 2 and n = 6, in one run.

Prints median and p99 (µs) of:
* the full control step as the flight loop calls it (plant A(x), B(x) callbacks included),
  θ-D with the compiled kernel, θ-D with the numpy reference path, and FSDRE;
* the θ-D compiled kernel alone (A(x), B(x) precomputed), to show what the Python callbacks cost;
and the FSDRE/θ-D ratio of medians. BLAS is pinned to one thread. Targets (issue): θ-D n = 6
median ≤ 5 µs and ≥ 100× faster than FSDRE; the full θ-D step within 2× of the kernel alone.

The full step and the kernel alone are timed once more in alternated blocks (``--blocks`` of
each, the same states): this machine's speed drifts by tens of percent within a minute, so
their ratio is taken from blocks that ran side by side (the median of the blocks' ratios),
not from two figures taken a FSDRE run apart.

Usage: python bench/bench_step.py [--steps N] [--terms K] [--blocks B]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from fsw.runtime.blas import pin_single_thread
from fsw.laws.fsdre import FsdreLaw
from fsw.laws.thetad import ThetaDLaw, ThetaDSettings
from fsw.laws.thetad_kernel import thetad_series
from sim.engine.run import design_for
from config.scenario import load_scenario

CASES = {
    2: ("benchmark2d", {}),
    6: ("fsw/plants/two_body.py", {"scenario": "two_body", "split": "initial"}),
}


def _states(scenario, count: int, rng: np.random.Generator) -> list[np.ndarray]:
    x0 = scenario.x0
    return [x0 * (1.0 + 0.05 * rng.standard_normal(x0.shape)) for _ in range(count)]


def _time(fn, ks, xs) -> np.ndarray:
    out = np.empty(len(ks))
    for i, (k, x) in enumerate(zip(ks, xs)):
        t0 = time.perf_counter_ns()
        fn(k, x)
        out[i] = time.perf_counter_ns() - t0
    return out / 1e3


def _stats(us: np.ndarray) -> tuple[float, float]:
    return float(np.median(us)), float(np.percentile(us, 99))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--terms", type=int, default=3)
    parser.add_argument("--blocks", type=int, default=6,
                        help="alternated blocks of the full step and the kernel alone")
    args = parser.parse_args()
    if not 1 <= args.blocks <= args.steps:
        parser.error(f"--blocks {args.blocks}: expected 1 to --steps ({args.steps})")
    pools = pin_single_thread()
    print(f"BLAS pools pinned: {pools}; {args.steps} steps per row, {args.terms} terms")
    rng = np.random.default_rng(1)
    print(f"{'n':>2} {'path':<34} {'median us':>10} {'p99 us':>10}")
    for n, (name, extra) in CASES.items():
        scenario = load_scenario(name, {**extra, "n_terms": args.terms, "guard": "off"})
        table = design_for(scenario)
        plant = scenario.plant
        ks = rng.integers(0, table.cycles, args.steps)
        xs = _states(scenario, args.steps, rng)
        laws = {
            "theta-D step (numba kernel)": ThetaDLaw(plant, table, ThetaDSettings(
                n_terms=args.terms, guard="off", kernel="numba")),
            "theta-D step (numpy reference)": ThetaDLaw(plant, table, ThetaDSettings(
                n_terms=args.terms, guard="off", kernel="numpy")),
            "FSDRE step": FsdreLaw(plant, table),
        }
        medians = {}
        for label, law in laws.items():
            law.step(0, xs[0])                                  # warm-up / compile
            steps = args.steps if "FSDRE" not in label else min(args.steps, 1000)
            med, p99 = _stats(_time(law.step, ks[:steps], xs[:steps]))
            medians[label] = med
            print(f"{n:>2} {label:<34} {med:>10.2f} {p99:>10.2f}")
        # the kernel alone: A(x), B(x) evaluated beforehand
        kern = laws["theta-D step (numba kernel)"]
        pre = [(plant.A(x), plant.B(x)) for x in xs]
        t0_all = table.arrays["T0"]
        lyap, cyc, mats = kern._packed

        def kernel_only(i: int, x: np.ndarray) -> None:
            a_x, b_x = pre[i]
            k = int(ks[i])
            thetad_series(kern._sizes, k, x, x, a_x, b_x, t0_all[k], lyap, cyc, mats, 1.0,
                          kern._theta_pow, args.terms, 0, kern._terms, kern._out, kern._work,
                          kern._cwork)

        med, p99 = _stats(_time(kernel_only, range(args.steps), xs))
        print(f"{n:>2} {'theta-D kernel alone (A, B given)':<34} {med:>10.2f} {p99:>10.2f}")
        full_step = laws["theta-D step (numba kernel)"].step
        size = max(1, args.steps // args.blocks)
        pairs = []
        for b in range(args.blocks):            # alternated: a drift hits both alike
            span = slice(b * size, (b + 1) * size)

            def timed_full():
                return float(np.median(_time(full_step, ks[span], xs[span])))

            def timed_alone():
                return float(np.median(_time(kernel_only, range(span.start, span.stop),
                                             xs[span])))

            if b % 2 == 0:                      # each first in every other block (the second
                full, alone = timed_full(), timed_alone()      # meets the first's warm lines)
            else:
                alone, full = timed_alone(), timed_full()
            pairs.append((full, alone))
        full, alone = np.median(pairs, axis=0)
        ratios = [f / a for f, a in pairs]
        print(f"{n:>2} full step / kernel alone, {args.blocks} alternated blocks: "
              f"{full:.2f} / {alone:.2f} us (medians), blocks' ratios median "
              f"{np.median(ratios):.2f}x (range {min(ratios):.2f}-{max(ratios):.2f}x)")
        ratio = medians["FSDRE step"] / medians["theta-D step (numba kernel)"]
        ratio_np = medians["FSDRE step"] / medians["theta-D step (numpy reference)"]
        print(f"{n:>2} FSDRE / theta-D median ratio: {ratio:.1f}x (numba), {ratio_np:.1f}x (numpy)")


if __name__ == "__main__":
    main()

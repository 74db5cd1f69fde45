"""Per-frame time of each estimator's step on the RLV (n = 4, every state measured), in one run.

Each estimator (the θ-D filter, compiled and its readable reference, the EKF, the recursive SDRE filter, the finite-horizon SDRE
filter) steps through the same frames: the RLV's initial state perturbed by the modest sensor's
noise, the downrange advancing by the nominal interval of a 50 Hz cycle, α̇ = 0. The estimators
are stepped in alternated blocks (``--blocks`` of ``--frames`` frames each, every estimator
restarted at each block), so a drift of this machine's speed falls on all of them alike. Prints
each one's median and p99 (µs) and the ratio of every median to the θ-D filter's; the θ-D
filter's offline table (its design time and rows) beside. BLAS is pinned to one thread.

The finite-horizon SDRE filter's cost per frame does not grow here (its closed form); its
recursion fallback would.

Usage: python bench/bench_estimators.py [--frames N] [--blocks B]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from fsw.runtime.blas import pin_single_thread
from config.plan import plan_of
from config.scenario import load_scenario
from fsw.estimation.factory import make_estimator

NAMES = ("thetad", "thetad-numpy", "ekf", "sdre", "fsdre")
NOISE = np.array([1.0, 0.002, 2.0, 0.002])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=400)
    parser.add_argument("--blocks", type=int, default=5)
    args = parser.parse_args()
    pin_single_thread()
    sc = load_scenario("rlv", {"estimator": "thetad",
                               "sensor": {"noise_std": NOISE.tolist(), "seed": 3}})
    plan = plan_of(sc)
    nav = plan.navigation
    split = sc.plant.A(sc.x0)                    # the RLV's split = "initial": A(x0)
    t0 = time.perf_counter()
    estimators = {name: make_estimator(name.partition("-")[0], sc.plant,
                                       replace(nav, kernel="numpy") if "numpy" in name else nav,
                                       split=split) for name in NAMES}
    design_s = time.perf_counter() - t0
    for est in estimators.values():              # the compiled twin's first call compiles
        est.step(sc.x0, 0.0, np.zeros(1))
        est.step(sc.x0, nav.h, np.zeros(1))
    rng = np.random.default_rng(3)
    ys = sc.x0 + NOISE * rng.standard_normal((args.frames, 4))
    u = np.zeros(1)
    times = {name: [] for name in NAMES}
    for _ in range(args.blocks):
        for name in NAMES:
            est = estimators[name]
            est.reset()
            for k in range(args.frames):
                start = time.perf_counter_ns()
                est.step(ys[k], k * nav.h, u)
                times[name].append(time.perf_counter_ns() - start)
    table = estimators["thetad"].table
    print(f"RLV, n = 4, {args.frames} frames x {args.blocks} blocks, h = {nav.h:.3f} ft a frame")
    print(f"θ-D filter table: {table.rows} rows (converged: {table.converged}); the four "
          f"estimators built in {design_s * 1e3:.1f} ms (two θ-D tables)")
    base = float(np.median(times["thetad"])) / 1e3
    print(f"{'estimator':<13} {'median µs':>10} {'p99 µs':>9} {'÷ θ-D':>7}")
    for name in NAMES:
        t = np.asarray(times[name]) / 1e3
        med = float(np.median(t))
        print(f"{name:<13} {med:>10.1f} {float(np.percentile(t, 99)):>9.1f} {med / base:>7.2f}")


if __name__ == "__main__":
    main()

"""The discrete θ-D step against the continuous one, in one run (the discrete-law issue's "the
online step costs no more than the continuous one").

For the 2-D benchmark (n = 2, 1 kHz) and the J2 formation (n = 6, 50-s updates, horizon T) the
same law object the flight software builds is stepped on states near the start, for random
rows: continuous θ-D, discrete θ-D (both compiled), and, for scale, the discrete FSDRE. Prints
medians and p99 (µs) and the discrete/continuous ratio of medians. BLAS is pinned to one
thread. A(x), B(x) are evaluated inside the step, as in flight. Then, inside the compiled code
(a compiled loop, no interpreter between calls): one zero-order hold, and the discrete step's
one compiled call with T0 alone and with every term: where its cost goes.

Usage: python bench/bench_discrete_step.py [--steps N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from numba import njit

from fsw.runtime.blas import pin_single_thread
from fsw.laws.factory import make_law
from fsw.laws.thetad_discrete_kernel import discrete_step_native, zoh
from config.plan import settings_of
from config.scenario import load_scenario
from config.plan import plan_of
from sim.engine.boot import initial_state
from sim.engine.run import design_for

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


@njit(cache=True)
def _holds(a, b, h, count):
    acc = 0.0
    for _ in range(count):
        phi, _gamma = zoh(a, b, h)
        acc += phi[0, 0]
    return acc


@njit(cache=True)
def _native_steps(sdc, ctx, x, u_prev, half, p_next, real_rows, cplx_rows, k, flags, params,
                  theta_pow, contributions, norms, count):
    used = 0
    for _ in range(count):
        used += discrete_step_native(sdc, ctx, x, u_prev, half, p_next, real_rows, cplx_rows, k,
                                     flags, params, theta_pow, x, contributions, norms)[0]
    return used


def _per_call_ns(fn, count: int = 20000) -> float:
    fn(10)                                               # compile / warm up
    return min(time.perf_counter_ns() - t0 for t0 in _starts(fn, count)) / count


def _starts(fn, count: int, repeats: int = 5):
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        fn(count)
        yield t0


def inside_the_compiled_call(label: str, law, x0: np.ndarray) -> None:
    """The discrete law's hold and its one compiled call, timed in a compiled loop."""
    plant = law.plant
    a = np.ascontiguousarray(plant.A(x0), dtype=float)
    b = np.ascontiguousarray(plant.B(x0), dtype=float)
    hold = _per_call_ns(lambda c: _holds(a, b, law._h, c))
    print(f"{label:<28} {'one hold (compiled loop)':<24} {hold / 1e3:>10.2f}")
    if law._native is None:
        return
    k = 3
    p_next = np.ascontiguousarray(law.p_next(k, None))
    for n_req in (1, law.n_terms):
        law._flags[1] = n_req
        ns = _per_call_ns(lambda c: _native_steps(
            law._sdc, law._native.ctx, x0, law._point.u_prev, law._point.half_step, p_next,
            law._real_rows, law._cplx_rows, k, law._flags, law._params, law._theta_pow,
            law._contrib, law._norms, c))
        print(f"{label:<28} {f'one call, {n_req} term(s)':<24} {ns / 1e3:>10.2f}")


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
            x0 = initial_state(plan_of(scenario))                 # J2: sets the chief context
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
        scenario = load_scenario(name, {**extra, "discrete": True})
        x0 = initial_state(plan_of(scenario))
        law = make_law("thetad", scenario.plant, design_for(scenario), settings_of(scenario))
        inside_the_compiled_call(label, law, x0)


if __name__ == "__main__":
    main()

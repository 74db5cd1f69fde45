"""Campaign throughput: cases per second, sequential vs batched vs parallel (Dask), in one run.

The 2-D benchmark (4000 cycles per case) with x0 dispersed uniformly in [-1.5, 1.5]²; every mode
runs the same cases and the batched rows are checked against the sequential ones.

Usage: python bench/bench_campaign.py [--samples 32] [--batch 32,128] [--workers 2]
"""

from __future__ import annotations

import argparse
import time

from fsw.runtime.blas import pin_single_thread
from sim.studies.campaign import CampaignSpec, run_campaign

DISPERSE = ["x0[0]=uniform(-1.5,1.5)", "x0[1]=uniform(-1.5,1.5)"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--samples", type=int, default=32)
    parser.add_argument("--batch", default="32,128")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    pin_single_thread()

    def timed(label, samples, **kw):
        spec = CampaignSpec("benchmark2d", samples, 11, DISPERSE, {})
        t0 = time.perf_counter()
        rows = run_campaign(spec, **kw)
        seconds = time.perf_counter() - t0
        return label, samples, seconds, rows

    results = [timed("sequential", args.samples)]
    seq_rows = results[0][3]
    for k in (int(b) for b in args.batch.split(",")):
        results.append(timed(f"batched K={k}", max(k, args.samples), batch=k))
    results.append(timed(f"parallel {args.workers} workers", args.samples, workers=args.workers))
    results.append(timed(f"parallel {args.workers} workers, batched K={args.samples // 2}",
                         args.samples, workers=args.workers, batch=max(1, args.samples // 2)))
    base = results[0][1] / results[0][2]
    print(f"{'mode':<34} {'cases':>5} {'seconds':>8} {'cases/s':>8} {'vs sequential':>13} "
          f"{'max |dJ|/J vs sequential':>24}")
    for label, n, seconds, rows in results:
        rate = n / seconds
        diff = max(abs(a["cost"] - b["cost"]) / abs(a["cost"]) for a, b in zip(seq_rows, rows))
        print(f"{label:<34} {n:>5} {seconds:>8.2f} {rate:>8.2f} {rate / base:>12.1f}x {diff:>24.1e}")


if __name__ == "__main__":
    main()

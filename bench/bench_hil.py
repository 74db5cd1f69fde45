"""Two-process HIL mode: cycles per second, round-trip latency, and the distance to the in-process
run, for the plants the link carries (one run each, printed as a table).

Usage: python bench/bench_hil.py [--scenarios benchmark2d,rlv,rlv5]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from fsw.blas import pin_single_thread
from fsw.gains import table as gain_table
from sim.engine.run import design_for, run_scenario
from sim.engine.hil import compare_in_process, run_two_process
from config.scenario import load_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", default="benchmark2d,rlv,rlv5")
    args = parser.parse_args()
    pin_single_thread()
    print(f"{'scenario':<12} {'cycles':>6} {'HIL cyc/s':>9} {'in-proc cyc/s':>13} "
          f"{'RTT med us':>10} {'RTT p99 us':>10} {'RTT max us':>10} {'re-sends':>8} "
          f"{'|dJ|/J':>9} {'max|du|':>9} {'max|dx_f|':>9}")
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.scenarios.split(","):
            scenario = load_scenario(name, {})
            gains = Path(tmp) / f"{name}.npz"
            gain_table.save(design_for(scenario), gains)
            run = run_two_process(scenario, name, gains, [], timeout_s=2.0)
            t0 = time.perf_counter()
            ref = run_scenario(scenario, gains, design=False)
            in_proc = ref.u.shape[0] / (time.perf_counter() - t0)
            d = compare_in_process(run, ref)
            s = run.link_stats()
            print(f"{name:<12} {s['cycles']:>6} {s['cycles_per_s']:>9.0f} {in_proc:>13.0f} "
                  f"{s['rtt_median_us']:>10.0f} {s['rtt_p99_us']:>10.0f} {s['rtt_max_us']:>10.0f} "
                  f"{s['retransmits']:>8} {d['cost_rel_diff']:>9.1e} {d['u_max_abs_diff']:>9.1e} "
                  f"{d['final_state_max_abs_diff']:>9.1e}")


if __name__ == "__main__":
    main()

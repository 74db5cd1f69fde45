"""Two-process HIL mode: cycles per second, round-trip latency, and the distance to the in-process
run, for the plants the link carries; then, on the RLV, the link under loss (a lossy UDP relay
between the processes, default timeouts and retries): completion, re-sends and wall time at each
loss rate (with as many duplicates and reorders as losses). One run each, printed as tables.

Usage: python bench/bench_hil.py [--scenarios benchmark2d,rlv,rlv5] [--loss 0,1,5,20]
       [--loss-scenario rlv]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from config.scenario import load_scenario
from fsw.runtime.blas import pin_single_thread
from fsw.gains import table as gain_table
from sim.engine.hil import HilAborted, compare_in_process, run_two_process
from sim.engine.run import design_for, run_scenario
from sim.engine.udp_relay import LossyRelay


def _clean(names: list[str], tmp: Path) -> None:
    print(f"{'scenario':<12} {'cycles':>6} {'HIL cyc/s':>9} {'in-proc cyc/s':>13} "
          f"{'RTT med us':>10} {'RTT p99 us':>10} {'RTT max us':>10} {'re-sends':>8} "
          f"{'|dJ|/J':>9} {'max|du|':>9} {'max|dx_f|':>9}")
    for name in names:
        scenario = load_scenario(name, {})
        gains = tmp / f"{name}.npz"
        gain_table.save(design_for(scenario), gains)
        run = run_two_process(scenario, name, gains, [])
        t0 = time.perf_counter()
        ref = run_scenario(scenario, gains, design=False)
        in_proc = ref.u.shape[0] / (time.perf_counter() - t0)
        d = compare_in_process(run, ref)
        s = run.link_stats()
        print(f"{name:<12} {s['cycles']:>6} {s['cycles_per_s']:>9.0f} {in_proc:>13.0f} "
              f"{s['rtt_median_us']:>10.0f} {s['rtt_p99_us']:>10.0f} {s['rtt_max_us']:>10.0f} "
              f"{s['retransmits']:>8} {d['cost_rel_diff']:>9.1e} {d['u_max_abs_diff']:>9.1e} "
              f"{d['final_state_max_abs_diff']:>9.1e}")


def _lossy(name: str, losses: list[float], tmp: Path) -> None:
    scenario = load_scenario(name, {})
    gains = tmp / f"{name}-loss.npz"
    gain_table.save(design_for(scenario), gains)
    print(f"\n{name} under loss (relay: loss = duplicates = reorders, each way)")
    print(f"{'loss %':>6} {'completed':>9} {'cycles':>6} {'re-sends':>8} {'wall s':>7} "
          f"{'same J as 0 %':>13} {'dropped':>7}")
    base = None
    for loss in losses:
        p = loss / 100.0
        relays = []

        def relay(port, p=p):
            relays.append(LossyRelay(port, loss=p, duplicate=p, reorder=p, seed=12))
            return relays[-1]

        t0 = time.perf_counter()
        try:
            run = run_two_process(scenario, name, gains, [], relay=relay)
            done, cycles, resends, cost = "yes", run.u.shape[0], run.retransmits, run.cost
        except HilAborted as exc:
            done, cycles, resends, cost = "NO", exc.stats.get("cycles", 0), \
                exc.stats.get("retransmits", 0), None
        wall = time.perf_counter() - t0
        base = cost if loss == losses[0] else base
        same = "-" if cost is None or base is None else ("yes" if cost == base else "NO")
        print(f"{loss:>6g} {done:>9} {cycles:>6} {resends:>8} {wall:>7.2f} {same:>13} "
              f"{relays[0].stats.dropped:>7}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", default="benchmark2d,rlv,rlv5")
    parser.add_argument("--loss", default="0,1,5,20", help="loss rates, percent")
    parser.add_argument("--loss-scenario", default="rlv")
    args = parser.parse_args()
    pin_single_thread()
    with tempfile.TemporaryDirectory() as tmp:
        if args.scenarios:
            _clean(args.scenarios.split(","), Path(tmp))
        if args.loss:
            _lossy(args.loss_scenario, [float(x) for x in args.loss.split(",")], Path(tmp))


if __name__ == "__main__":
    main()

"""Two-process HIL mode (the float64 wire): cycles per second, round-trip latency, and the
distance to the in-process run, for the plants the link carries; then the link under loss (a
lossy UDP relay between the processes, default timeouts and retries): completion, re-sends, wall
time and whether the run is still the in-process run bit for bit, at each loss rate (with as many
duplicates and reorders as losses); and realtime runs (the truth on the wall clock, not
waiting): deadline misses, start lateness and the round trip's percentiles, with a flight
process slowed on purpose. One run each, printed as tables.

Usage: python bench/bench_hil.py [--scenarios benchmark2d,rlv,rlv5,j2formation,consensus]
       [--loss 0,5,20] [--loss-scenarios benchmark2d,rlv,j2formation,consensus]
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


def _in_process(scenario, gains):
    """The in-process run of ``scenario`` (a formation's by its own runner)."""
    if scenario.cfg.kind == "consensus":
        from sim.engine.formation_run import run_consensus

        return run_consensus(scenario, gains, design=False, outputs={})
    return run_scenario(scenario, gains, design=False)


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
        ref = _in_process(scenario, gains)
        in_proc = ref.u.shape[0] / (time.perf_counter() - t0)
        d = compare_in_process(run, ref)
        s = run.link_stats()
        print(f"{name:<12} {s['cycles']:>6} {s['cycles_per_s']:>9.0f} {in_proc:>13.0f} "
              f"{s['rtt_median_us']:>10.0f} {s['rtt_p99_us']:>10.0f} {s['rtt_max_us']:>10.0f} "
              f"{s['retransmits']:>8} {d['cost_rel_diff']:>9.1e} {d['u_max_abs_diff']:>9.1e} "
              f"{d['final_state_max_abs_diff']:>9.1e}")


def _lossy(names: list[str], losses: list[float], tmp: Path) -> None:
    print("\nunder loss (relay: loss = duplicates = reorders, each way; default timeouts and "
          "retries); 'bits' = the commands, cost and final state are the in-process run's")
    print(f"{'scenario':<12} {'loss %':>6} {'completed':>9} {'cycles':>6} {'re-sends':>8} "
          f"{'wall s':>7} {'bits':>5} {'dropped':>7}")
    for name in names:
        scenario = load_scenario(name, {})
        gains = tmp / f"{name}-loss.npz"
        gain_table.save(design_for(scenario), gains)
        ref = _in_process(scenario, gains)
        for loss in losses:
            p = loss / 100.0
            relays = []

            def relay(port, p=p):
                relays.append(LossyRelay(port, loss=p, duplicate=p, reorder=p, seed=12))
                return relays[-1]

            t0 = time.perf_counter()
            try:
                run = run_two_process(scenario, name, gains, [], relay=relay)
                d = compare_in_process(run, ref)
                same = all(d[k] == 0 for k in ("cost_rel_diff", "u_max_abs_diff",
                                               "final_state_max_abs_diff"))
                done, cycles, resends = "yes", run.u.shape[0], run.retransmits
                bits = "yes" if same and cycles == ref.u.shape[0] else "NO"
            except HilAborted as exc:
                done, cycles, resends, bits = ("NO", exc.stats.get("cycles", 0),
                                               exc.stats.get("retransmits", 0), "-")
            wall = time.perf_counter() - t0
            print(f"{name:<12} {loss:>6g} {done:>9} {cycles:>6} {resends:>8} {wall:>7.2f} "
                  f"{bits:>5} {relays[0].stats.dropped:>7}")


def _realtime(specs: list[str], tmp: Path) -> None:
    """Realtime HIL runs (the truth on the wall clock, not waiting): ``specs`` are
    SCENARIO@ACCEL or SCENARIO@ACCEL/SLOW_US (a flight process slowed by SLOW_US a step)."""
    print("\nrealtime (--pacing realtime: the truth does not wait; deadline = half the wall "
          "period; a miss flies the last command)")
    print(f"{'scenario':<12} {'accel':>6} {'slow us':>7} {'period ms':>9} {'cycles':>6} "
          f"{'misses':>6} {'late':>5} {'late max us':>11} {'jitter p99':>10} {'RTT p50':>7} "
          f"{'RTT p90':>7} {'RTT p99':>7} {'outcome':>12}")
    for spec in specs:
        name, _, rest = spec.partition("@")
        accel_text, _, slow = rest.partition("/")
        accel, slow = float(accel_text or 1), slow or "0"
        scenario = load_scenario(name, {"accel": accel})
        gains = tmp / f"{name}-rt.npz"
        gain_table.save(design_for(scenario), gains)
        run = run_two_process(scenario, name, gains, [f"accel = {accel}"], pacing="realtime",
                              flight_args=["--slow-us", slow])
        s = run.link_stats()
        touchdown = run.outcome.get("touchdown")
        tracking = run.outcome.get("tracking")
        outcome = ("lands" if touchdown and touchdown.get("ok") else "crashes" if touchdown
                   else f"{tracking['position_error_m'] * 1e3:.1f} mm" if tracking
                   else "ends")
        period_ms = scenario.dt_ns / 1e6 / accel if scenario.cfg.rate == 0 else \
            1e3 / scenario.cfg.rate / accel
        print(f"{name:<12} {accel:>6g} {slow:>7} {period_ms:>9.2f} {run.u.shape[0]:>6} "
              f"{s['deadline_misses']:>6} {s['late_cycles']:>5} {s['lateness_max_us']:>11.0f} "
              f"{s['jitter_p99_us']:>10.1f} {s['rtt_median_us']:>7.0f} {s['rtt_p90_us']:>7.0f} "
              f"{s['rtt_p99_us']:>7.0f} {outcome:>12}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", default="benchmark2d,rlv,rlv5,j2formation,consensus")
    parser.add_argument("--loss", default="0,5,20", help="loss rates, percent")
    parser.add_argument("--loss-scenarios", default="benchmark2d,rlv,j2formation,consensus")
    parser.add_argument("--realtime", default="rlv@5,rlv@5/1500,rlv@5/3000,j2formation@1000,"
                                              "j2formation@5000,j2formation@20000,consensus@1",
                        help="realtime runs, SCENARIO@ACCEL[/SLOW_US] (empty: none)")
    args = parser.parse_args()
    pin_single_thread()
    with tempfile.TemporaryDirectory() as tmp:
        if args.scenarios:
            _clean(args.scenarios.split(","), Path(tmp))
        if args.realtime:
            _realtime(args.realtime.split(","), Path(tmp))
        if args.loss:
            _lossy(args.loss_scenarios.split(","), [float(x) for x in args.loss.split(",")],
                   Path(tmp))


if __name__ == "__main__":
    main()

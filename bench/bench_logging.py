"""Logging overhead: the loop's wall time without the MCAP log and with it, written by the
log-writer process and inline, in one run.

Runs each scenario ``--repeats`` times without a log, with the writer process and with the
inline writer (alternating), and prints per writer the median loop wall (``loop_wall_s``: truth,
flight software, logging, and the writer's settling), the overhead against no log (goal ≤ 15 %),
the logging's cost per cycle (µs), the file size per 1000 cycles, and the control step's median
(it must not include serialization).

The overhead is the difference of two runs' walls, so this machine's drift (tens of percent over
minutes) moves it by as much as it measures. The last two columns are measured inside logged
runs of their own (alternated with the others; their walls are not the overhead's, since the
timing adds ~0.3 µs a cycle): the time the loop's thread spends in the log's observer (its
per-cycle call, its events and its wait for the writer at the end; the flight software's
events, handed over after the loop, count here too: a handful a run), per cycle and as a share
of the same run's loop wall (medians over the repeats): what logging costs the loop in its own
calls, without what they leave the rest of the cycle (colder caches) or the other core's work
on the shared cache and memory.

``--other-core`` adds, per scenario, the loop without a log beside a process that encodes JSON
in a loop on the other core (as a log writer does), alternated with the same loop beside an
idle core: how much work on the other core slows this one on the machine at hand (the cores
share caches and memory; on a virtual machine they may be siblings of one physical core).

``--capture-floor`` adds, per scenario, the loop with the log opened (by the writer process) but
the loop's per-cycle calls into it made no-ops (``Track.keep_frames`` and the observer's
``on_cycle``: no frame kept, no window cut or handed over, nothing for the writer to write),
alternated with the loop without a log and
with the whole log: what the log costs the loop beyond its capture and hand-over (the observer's
dispatch, the open log and its writer waiting). A diagnostic: the file it writes is empty of
cycles.

Usage: python bench/bench_logging.py [--scenarios benchmark2d,rlv] [--repeats 5] [--other-core]
       [--capture-floor]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from fsw.runtime.blas import pin_single_thread
from fsw.gains import table as gain_table
from sim.engine.formation_run import run_consensus
from sim.engine.run import design_for, outputs_of, run_scenario
from config.scenario import load_scenario
from sim.engine.track import Track
from sim.engine.observers.mcap import McapObserver

#: ns the loop's thread spent in the MCAP observer since the last reset (the timed methods below)
_in_log = [0]


def _timed(method):
    def timed(*args, **kwargs):
        t0 = time.perf_counter_ns()
        try:
            return method(*args, **kwargs)
        finally:
            _in_log[0] += time.perf_counter_ns() - t0
    return timed


_UNTIMED = {name: getattr(McapObserver, name) for name in ("on_cycle", "on_event", "settle")}


def _time_the_log(on: bool) -> None:
    """Time the observer's calls (per cycle, events, the settle at the loop's end), or not."""
    for name, method in _UNTIMED.items():
        setattr(McapObserver, name, _timed(method) if on else method)


def _run(scenario, gains: Path, path: Path | None, writer: str):
    """(loop wall s, control-step times ns, cycles) of one run from ``gains``."""
    outputs = outputs_of(path, log_writer=writer)
    if scenario.cfg.kind == "consensus":
        res = run_consensus(scenario, gains, design=False, outputs=outputs)
        return (res.wall_s, np.concatenate([recs.column("step_ns") for recs in res.records]),
                len(res.records[0]))
    res = run_scenario(scenario, gains, design=False, outputs=outputs)
    return res.loop_wall_s, res.step_ns, res.u.shape[0]


#: what the other core does in ``--other-core``: JSON of small dicts of floats, in a loop
_BUSY = ("import json\n"
         "d = [{'cycle': i, 'x': [float(i)] * 8, 'event': 'none'} for i in range(50)]\n"
         "while True:\n    json.dumps(d)\n")


def _other_core(scenario, gains: Path, repeats: int) -> tuple[float, float, float, float]:
    """(loop s beside an idle core, beside a busy one, step medians µs likewise), medians of
    ``repeats`` alternated pairs of runs without a log."""
    idle, busy = [], []
    for _ in range(repeats):
        for runs, load in ((idle, False), (busy, True)):
            proc = subprocess.Popen([sys.executable, "-c", _BUSY]) if load else None
            try:
                if proc is not None:
                    time.sleep(0.2)                  # its interpreter up and encoding
                wall, step_ns, _ = _run(scenario, gains, None, "auto")
            finally:
                if proc is not None:
                    proc.kill()
                    proc.wait()
            runs.append((wall, float(np.median(step_ns)) / 1e3))
    return (float(np.median([w for w, _ in idle])), float(np.median([w for w, _ in busy])),
            float(np.median([s for _, s in idle])), float(np.median([s for _, s in busy])))


def _capture_floor(scenario, gains: Path, path: Path, repeats: int) -> tuple[float, float, float]:
    """(loop s without a log, with it, with it but the capture a no-op): medians of ``repeats``
    alternated rounds of the three."""
    keep = Track.keep_frames
    walls: dict[str, list[float]] = {"none": [], "log": [], "floor": []}
    for _ in range(repeats):
        for mode in walls:
            if mode == "floor":
                McapObserver.on_cycle = lambda self, k, t_ns, cycle: None
                Track.keep_frames = lambda self: None
            try:
                walls[mode].append(_run(scenario, gains, None if mode == "none" else path,
                                        "process")[0])
            finally:
                McapObserver.on_cycle, Track.keep_frames = _UNTIMED["on_cycle"], keep
    return tuple(float(np.median(walls[m])) for m in ("none", "log", "floor"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", default="benchmark2d,rlv,j2formation,consensus")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--other-core", action="store_true",
                        help="also time the no-log loop beside a busy other core")
    parser.add_argument("--capture-floor", action="store_true",
                        help="also time the logged loop with its per-cycle capture a no-op")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error(f"--repeats {args.repeats}: expected an integer >= 1")
    pin_single_thread()
    print(f"{'scenario':<12} {'writer':<8} {'cycles':>6} {'loop no log s':>13} {'loop log s':>10} "
          f"{'overhead':>8} {'log us/cyc':>10} {'kB/1000 cyc':>11} {'step med us (no log / log)':>27}"
          f" {'in loop us/cyc':>14} {'in-loop share':>13}")
    modes = (None, "process", "inline")
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.scenarios.split(","):
            scenario = load_scenario(name, {})
            gains = Path(tmp) / f"{name}.npz"
            gain_table.save(design_for(scenario), gains)
            walls = {m: [] for m in modes}
            steps = {m: [] for m in modes}
            size = {}
            inside = {m: [] for m in modes}
            cycles = 0
            for _ in range(args.repeats):
                for mode in modes:
                    path = Path(tmp) / f"{name}.mcap" if mode else None
                    wall, step_ns, cycles = _run(scenario, gains, path, mode or "auto")
                    walls[mode].append(wall)
                    steps[mode].append(float(np.median(step_ns)) / 1e3)
                    if mode:
                        size[mode] = path.stat().st_size
                        _in_log[0] = 0
                        _time_the_log(True)
                        try:
                            wall = _run(scenario, gains, path, mode)[0]
                        finally:
                            _time_the_log(False)
                        inside[mode].append((_in_log[0] * 1e-9, wall))
            w0 = np.median(walls[None])
            for mode in modes[1:]:
                w1 = np.median(walls[mode])
                print(f"{name:<12} {mode:<8} {cycles:>6} {w0:>13.3f} {w1:>10.3f} "
                      f"{100 * (w1 / w0 - 1):>7.1f}% {(w1 - w0) / cycles * 1e6:>10.1f} "
                      f"{size[mode] / cycles:>11.1f} {np.median(steps[None]):>13.1f} / "
                      f"{np.median(steps[mode]):<11.1f} "
                      f"{np.median([t for t, _ in inside[mode]]) / cycles * 1e6:>14.1f} "
                      f"{100 * np.median([t / w for t, w in inside[mode]]):>12.1f}%")
            if args.other_core:
                w_idle, w_busy, s_idle, s_busy = _other_core(scenario, gains, args.repeats)
                print(f"{name:<12} no log beside an idle / a busy other core: loop "
                      f"{w_idle:.3f} / {w_busy:.3f} s ({100 * (w_busy / w_idle - 1):+.1f} %), "
                      f"step median {s_idle:.1f} / {s_busy:.1f} us "
                      f"({100 * (s_busy / s_idle - 1):+.1f} %)")
            if args.capture_floor:
                w_none, w_log, w_floor = _capture_floor(scenario, gains, Path(tmp) / "floor.mcap",
                                                        args.repeats)
                print(f"{name:<12} no log / log / log with the capture a no-op (writer process): "
                      f"loop {w_none:.3f} / {w_log:.3f} / {w_floor:.3f} s "
                      f"({100 * (w_log / w_none - 1):+.1f} % / {100 * (w_floor / w_none - 1):+.1f} %)")


if __name__ == "__main__":
    main()

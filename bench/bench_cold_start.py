"""A run's first start on a fresh machine against its next ones: ``thetad run`` with an empty
numba cache (every compiled kernel compiled first, as after a clean clone) and with a warm one,
alternated, in one run.

Each run is its own process (``python -m sim.app.main run SCENARIO --no-log --json``) with
``NUMBA_CACHE_DIR`` pointing at a new empty folder (cold) or at one folder the first warm run
filled (warm; that filling run is not counted), so the repository's own ``__pycache__`` is
neither read nor touched. Printed: the median process wall of each, their difference (what the
compile costs a first run), and the runs' own ``timing.design_s`` and ``timing.loop_wall_s``
(the loop's wall does not include the compile: the flight software compiles at boot).

Usage: python bench/bench_cold_start.py [--scenario benchmark2d] [--repeats 3]
       [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _run(scenario: str, overrides: list[str], cache: Path, out: Path) -> tuple[float, dict]:
    """(process wall s, the run's JSON summary) of one run with numba's cache at ``cache``."""
    cmd = [sys.executable, "-m", "sim.app.main", "run", scenario, "--no-log", "--json",
           "--out-dir", str(out)]
    for item in overrides:
        cmd += ["--set", item]
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    t0 = time.perf_counter()
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"bench_cold_start: '{' '.join(cmd)}' exited {done.returncode}:\n"
                         f"{done.stderr.strip()}")
    return wall, json.loads(done.stdout)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="benchmark2d")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="a scenario override, as `thetad run --set`")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    walls: dict[str, list[float]] = {"cold": [], "warm": []}
    design: dict[str, list[float]] = {"cold": [], "warm": []}
    loop: dict[str, list[float]] = {"cold": [], "warm": []}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        warm_cache = root / "warm-cache"
        _run(args.scenario, args.overrides, warm_cache, root / "fill")      # fills the cache
        for i in range(args.repeats):
            for kind in ("cold", "warm"):
                cache = root / f"cold-cache-{i}" if kind == "cold" else warm_cache
                wall, summary = _run(args.scenario, args.overrides, cache, root / f"{kind}-{i}")
                walls[kind].append(wall)
                design[kind].append(summary["timing"]["design_s"])
                loop[kind].append(summary["timing"]["loop_wall_s"])
                print(f"  {kind} run {i + 1}: {wall:.2f} s", flush=True)
    med = {kind: statistics.median(v) for kind, v in walls.items()}
    print(f"{args.scenario} ({args.repeats} alternated pairs, medians):")
    for kind in ("cold", "warm"):
        print(f"  {kind:4s} cache: process wall {med[kind]:6.2f} s, design "
              f"{statistics.median(design[kind]):.3f} s, loop {statistics.median(loop[kind]):.3f} s")
    pairs = [c - w for c, w in zip(walls["cold"], walls["warm"])]
    print(f"  the compile on a cold cache: {med['cold'] - med['warm']:.2f} s "
          f"(median of the pairs' differences {statistics.median(pairs):.2f} s); "
          f"cold / warm {med['cold'] / med['warm']:.1f}x")


if __name__ == "__main__":
    main()

"""Record the golden logs and their run summaries (``python -m tests.data.golden.record [NAME …]``).

The golden logs are held by ``tests/test_golden.py``: every log must still verify bit for bit,
and re-running its scenario must print the same numbers. Re-record only when a change is *meant*
to change the flight software's numbers, or the numeric kernels they are computed with, and say
so in the commit.

History: recorded first by the code before the one-engine refactor, on an AVX-512 machine
(OpenBLAS ``SkylakeX`` kernels), and verified bit for bit there until 2026-12-16. On an AVX2
machine those logs replay within 2.7e-15 relative (``thetad verify --rtol``; the FSDRE, consensus
and J2 commands differ in their last bits) and the RLV's ill-conditioned gain design moves its
first command by 2.7e-9 relative. The numeric kernels are pinned since (fsw/runtime/portable_kernels.py)
and the runs below were re-recorded with the pins, by the code that had verified the originals,
with the settings the originals were made with (:data:`LEGACY_SETS`); the HIL flight log
(``rlv-hil-flight``) still verified bit for bit and was kept.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: name -> (scenario, --set overrides); a few hundred cycles each.
RUNS: dict[str, tuple[str, list[str]]] = {
    "benchmark2d": ("benchmark2d", ["tf=0.4"]),
    "benchmark2d-fsdre": ("benchmark2d", ["tf=0.3", 'controller="fsdre"']),
    "benchmark2d-faults": ("benchmark2d", [
        "tf=0.4", "sensor={noise_std=0.001, seed=7}",
        'faults=[{kind="sensor_dropout", start_s=0.1, end_s=0.13}, '
        '{kind="actuator_stuck", start_s=0.2, end_s=0.25}]']),
    "rlv": ("rlv", ["t_max=6.0"]),
    "rlv5": ("rlv5", ["t_max=4.0"]),
    "j2formation": ("j2formation", ['horizon=""', "tf=3000.0"]),
    "consensus": ("consensus", ["tf=1.5", 'faults=[{kind="sensor_dropout", vehicle="sat3", '
                                          'start_s=0.5, end_s=0.525}]']),
}

#: the settings the first golden logs were made with (their keys did not exist yet): the readable
#: truth and flight model, and the nearest row's time-to-go
LEGACY_SETS = ('truth_kernel="numpy"', 'model_kernel="numpy"', 'time_to_go="row"')

#: Summary keys that a refactor must leave unchanged (timing, paths and config excluded).
NUMBER_KEYS = ("cycles", "cost", "cost_terms", "cost_docking", "final_state", "u0", "u_max_abs",
               "guard", "events", "modes", "touchdown", "tracking", "docking", "fault_events")


def numbers_of(summary: dict) -> dict:
    """The summary's numbers that a refactor must not change."""
    out = {k: summary[k] for k in NUMBER_KEYS if k in summary}
    out["gain_table_hash"] = summary["gain_table"]["hash"]
    return out


def thetad(*args: str) -> str:
    return subprocess.run([sys.executable, "-m", "sim.app.main", *args], check=True,
                          capture_output=True, text=True).stdout


def main(names: list[str]) -> None:
    """Re-record the named runs (all, and the HIL flight log, when none is named)."""
    numbers_file = HERE / "numbers.json"
    numbers = json.loads(numbers_file.read_text()) if numbers_file.exists() else {}
    for name in names or RUNS:
        scenario, sets = RUNS[name]
        log = HERE / f"{name}.mcap"
        args = ["run", scenario, "--json", "--out", str(log), "--out-dir", str(HERE / "tmp")]
        for s in (*LEGACY_SETS, *sets):
            args += ["--set", s]
        numbers[name] = numbers_of(json.loads(thetad(*args)))
        print(name, log.stat().st_size, "bytes")
    if not names:
        hil_log = HERE / "rlv-hil-flight.mcap"
        thetad("hil", "rlv", "--set", "t_max=3.0", "--out-dir", str(HERE / "tmp"), "--json")
        (HERE / "tmp" / "flight.mcap").replace(hil_log)
    numbers_file.write_text(json.dumps(numbers, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main(sys.argv[1:])

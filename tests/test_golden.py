"""Golden logs (tests/data/golden; their history is in record.py), held against every change.

Every log must verify bit for bit with today's flight software, and re-running its scenario with
the same settings must print the same numbers (costs, final states, commands, guard and event
counts, modes, outcomes): to the bit with the readable truth and flight model
(``truth_kernel = model_kernel = "numpy"``, the paths the logs were recorded with), and to
rounding (relative 1e-9, or 1e-9 absolute) with the compiled ones, the default. Logs recorded
before those keys existed replay with the values of their time (replay/migrations.py) (``numpy``; ``time_to_go = "row"``, the
nearest row's time-to-go, which the runs here set too: the default since is the exact one, which
changes the RLV's numbers on purpose, tests/test_time_to_go.py). See tests/data/golden/record.py
for how they were made.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from replay.log_reader import read_log
from replay.verify import verify_log
from tests.data.golden.record import RUNS, numbers_of

GOLDEN = Path(__file__).parent / "data" / "golden"
NUMBERS = json.loads((GOLDEN / "numbers.json").read_text())


@pytest.mark.parametrize("name", [*RUNS, "rlv-hil-flight"])
def test_golden_log_verifies_bit_for_bit(name):
    log = read_log(GOLDEN / f"{name}.mcap")
    assert log.complete
    compared, mismatch, details = verify_log(log)
    assert mismatch is None, mismatch
    expected = NUMBERS[name]["cycles"] if name in NUMBERS else 150
    assert compared == expected
    if name == "consensus":
        assert details["commands_compared"] == 3 * expected


def _numbers(name, tmp_path, capsys, kernel):
    """The run's numbers with the truth and the flight model on the ``kernel`` path."""
    from sim.app.main import main

    scenario, sets = RUNS[name]
    args = ["run", scenario, "--json", "--no-log", "--out-dir", str(tmp_path),
            "--set", f'truth_kernel="{kernel}"', "--set", f'model_kernel="{kernel}"',
            "--set", 'time_to_go="row"']              # the time-to-go they were recorded with
    for s in sets:
        args += ["--set", s]
    assert main(args) == 0
    numbers = numbers_of(json.loads(capsys.readouterr().out))
    return {k: numbers.get(k) for k in NUMBERS[name]}


def _close(a, b, path=""):
    """Equal, with floats to a relative 1e-9 or an absolute 1e-9 (in their units: the J2
    tracking error is a km-scale difference of 7000-km positions, so a few ulps of those);
    returns the first difference."""
    if isinstance(a, float) and isinstance(b, float):
        return None if abs(a - b) <= 1e-9 * max(abs(a), abs(b)) + 1e-9 else f"{path}: {a} != {b}"
    if isinstance(a, dict) and isinstance(b, dict) and a.keys() == b.keys():
        return next((d for k in a if (d := _close(a[k], b[k], f"{path}.{k}"))), None)
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return next((d for i, (x, y) in enumerate(zip(a, b)) if (d := _close(x, y, f"{path}[{i}]"))),
                    None)
    return None if a == b else f"{path}: {a!r} != {b!r}"


@pytest.mark.parametrize("name", list(RUNS))
def test_golden_run_prints_the_same_numbers(name, tmp_path, capsys):
    assert _numbers(name, tmp_path, capsys, "numpy") == NUMBERS[name]


@pytest.mark.parametrize("name", list(RUNS))
def test_golden_run_compiled_prints_the_same_numbers_to_rounding(name, tmp_path, capsys):
    """The compiled truth and flight model; the gain table may differ in its last bits too
    (its A0 is the compiled A(x0)), so its hash is not compared."""
    numbers = _numbers(name, tmp_path, capsys, "numba")
    golden = dict(NUMBERS[name])
    numbers.pop("gain_table_hash"), golden.pop("gain_table_hash")
    assert _close(numbers, golden) is None

"""Golden logs (tests/data/golden): recorded before the one-engine refactor, held ever since.

Every log must verify bit for bit with today's flight software, and re-running its scenario with
the same settings must print the same numbers (costs, final states, commands, guard and event
counts, modes, outcomes). See tests/data/golden/record.py for how they were made.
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


@pytest.mark.parametrize("name", list(RUNS))
def test_golden_run_prints_the_same_numbers(name, tmp_path, capsys):
    from sim.app.main import main

    scenario, sets = RUNS[name]
    args = ["run", scenario, "--json", "--no-log", "--out-dir", str(tmp_path)]
    for s in sets:
        args += ["--set", s]
    assert main(args) == 0
    numbers = numbers_of(json.loads(capsys.readouterr().out))
    golden = NUMBERS[name]
    assert {k: numbers.get(k) for k in golden} == golden

"""docs/cli.md's table of the ``--json`` summary keys is the real one: every key a run prints is
documented there, and every key documented there is printed by some scenario's run (no stale
row). The table's first column lists the keys, its second names the nested keys of ``timing``
and ``log``."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from sim.app.main import main

DOC = Path(__file__).resolve().parents[1] / "docs" / "cli.md"

RUNS = {"benchmark2d": ["--set", "tf=0.2"], "rlv": ["--set", "t_max=1"],
        "consensus": ["--set", "tf=0.2"], "j2formation": ["--set", 'horizon="0.01T"'],
        "rlv+ekf": ["--set", "t_max=0.2", "--set", 'estimator="ekf"',
                    "--set", "sensor={noise_std=[1.0, 0.002, 2.0, 0.002]}"]}


def _table() -> dict[str, str]:
    """key → the meaning cell, from the table under "## JSON summary"."""
    text = DOC.read_text().split("## JSON summary", 1)[1]
    rows = {}
    for line in text.splitlines()[1:]:
        if line.startswith("## "):
            break
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 2 and cells[0].startswith("`"):
            for key in re.findall(r"`([^`]+)`", cells[0]):
                rows[key] = "|".join(cells[1:])
    return rows


@pytest.fixture(scope="module")
def summaries(tmp_path_factory):
    out = {}
    for name, extra in RUNS.items():
        folder = tmp_path_factory.mktemp(name.replace("+", "-"))
        import contextlib
        import io

        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            assert main(["run", name.split("+")[0], "--json", "--out-dir", str(folder),
                         *extra]) == 0
        out[name] = json.loads(buf.getvalue())
    return out


def test_every_printed_key_is_documented(summaries):
    documented = _table()
    for name, summary in summaries.items():
        missing = sorted(set(summary) - set(documented))
        assert not missing, f"{name}: undocumented --json keys {missing} (docs/cli.md)"
        for parent in ("timing", "log"):
            cell = documented[parent]
            nested = sorted(k for k in summary.get(parent, {}) if f"`{k}`" not in cell)
            assert not nested, f"{name}: undocumented {parent} keys {nested} (docs/cli.md)"


def test_every_documented_key_is_printed_by_some_run(summaries):
    printed = set().union(*(set(s) for s in summaries.values()))
    stale = sorted(set(_table()) - printed - {"rrd"})       # rrd: only with --rrd
    assert not stale, f"docs/cli.md documents keys no run prints: {stale}"

"""The twin table (sim/twins.py) drives this test: every numerics twin is flown both ways on each
of its scenarios, and the two runs' numbers (cost and its terms, final state, first and largest
commands, guard and event counts, modes, outcome) hold its contract: the same bits, or
agreement to its rtol."""

from __future__ import annotations

import importlib
import math

import pytest

from config.scenario import load_scenario
from fsw.executive import compiled_tick
from fsw.gains import table as gain_table
from sim.engine.kinds import run_and_summarize
from sim.engine.run import design_for
from sim.twins import CONTRACTS, TWINS

#: what is compared of a run's summary (its timing and paths are not numbers of the run)
NUMBERS = ("cost", "cost_terms", "final_state", "u0", "u_max_abs", "guard", "events", "modes",
           "outcome", "cycles", "docking", "vehicles", "estimation")

CASES = [(twin, scenario) for twin in TWINS for scenario in twin.scenarios]


def _resolve(dotted: str):
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            target = importlib.import_module(".".join(parts[:i]))
            break
        except ImportError:
            continue
    for attribute in parts[i:]:
        target = getattr(target, attribute)
    return target


@pytest.mark.parametrize("twin", TWINS, ids=[t.switch + ":" + t.name for t in TWINS])
def test_each_twin_names_two_functions_and_a_contract(twin):
    for reference, compiled in twin.pairs:
        assert callable(_resolve(reference)) and callable(_resolve(compiled))
    assert twin.contract in CONTRACTS and (twin.rtol > 0) == (twin.contract == "rtol")
    assert twin.scenarios


@pytest.fixture(scope="module")
def tables(tmp_path_factory):
    """One gain table a scenario (the switches do not change the design)."""
    made = {}

    def table_for(name, sets):
        key = (name, repr(sets))
        if key not in made:
            path = tmp_path_factory.mktemp("twins") / "gains.npz"
            gain_table.save(design_for(load_scenario(name, dict(sets))), path)
            made[key] = path
        return made[key]
    return table_for


def _run(twin, scenario, tables, compiled: bool, monkeypatch) -> dict:
    name, sets = scenario
    overrides = {**dict(sets), "overrun": "none"}   # a full series every cycle: no timing
    if twin.switch == "compiled_tick":
        if not compiled:
            monkeypatch.setattr(compiled_tick.CompiledTick, "of",
                                classmethod(lambda cls, ex: (None, "the twin test")))
    else:
        overrides[twin.switch] = twin.values[1 if compiled else 0]
    try:
        summary = run_and_summarize(load_scenario(name, overrides), tables(name, sets),
                                    design=False)
    finally:
        monkeypatch.undo()
    expected_tick = "numba" if compiled or twin.switch != "compiled_tick" else "numpy"
    if twin.switch == "compiled_tick":
        assert summary["paths"]["tick"] == expected_tick
    return {k: summary[k] for k in NUMBERS if k in summary}


def _leaves(value, path=""):
    if isinstance(value, dict):
        for k in sorted(value):
            yield from _leaves(value[k], f"{path}.{k}")
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            yield from _leaves(v, f"{path}[{i}]")
    else:
        yield path, value


@pytest.mark.slow
@pytest.mark.parametrize("twin, scenario", CASES,
                         ids=[f"{t.switch}-{s[0]}{'-' + str(dict(s[1])) if s[1] else ''}"
                              for t, s in CASES])
def test_each_twin_holds_its_contract(twin, scenario, tables, monkeypatch):
    reference = _run(twin, scenario, tables, False, monkeypatch)
    compiled = _run(twin, scenario, tables, True, monkeypatch)
    if twin.contract == "bits":
        assert compiled == reference
        return
    a, b = dict(_leaves(reference)), dict(_leaves(compiled))
    assert a.keys() == b.keys()
    for where, ref in a.items():
        got = b[where]
        if isinstance(ref, float) and not isinstance(ref, bool):
            assert math.isclose(got, ref, rel_tol=twin.rtol, abs_tol=twin.rtol), \
                (twin.name, where, ref, got)
        else:
            assert got == ref, (twin.name, where)

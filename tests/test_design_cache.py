"""The design cache (sim/engine/design_cache.py): a second run of the same configuration
designs nothing and says so, with the same table to the bit; another design or a damaged entry
is never taken."""

from __future__ import annotations

import numpy as np
import pytest

from config.scenario import load_scenario
from fsw.gains import table as gain_table
from sim.engine import design_cache
from config.plan import plan_of
from sim.engine.boot import initial_state
from sim.engine.run import run_scenario


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    monkeypatch.setenv(design_cache.ENV, str(folder))
    return folder


def _key(scenario):
    plan = plan_of(scenario)
    x0 = initial_state(plan)
    return design_cache.design_key(plan, plan.design.inputs(x0), x0)


def test_a_second_run_of_the_same_design_designs_nothing(cache, tmp_path, monkeypatch):
    import sim.engine.boot as boot

    sc = load_scenario("rlv", {"t_max": 2.0})
    first = run_scenario(sc, tmp_path / "a.npz")

    def no_design(*args, **kwargs):
        raise AssertionError("designed although the cache holds the design")

    monkeypatch.setattr(boot, "design_table", no_design)
    second = run_scenario(sc, tmp_path / "b.npz")
    assert not first.design_cached and second.design_cached
    assert second.table_hash == first.table_hash
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    assert np.array_equal(second.u, first.u)               # the same run, to the bit
    assert len(list(cache.glob("*.npz"))) == 1


def test_another_design_is_another_entry(cache):
    base = load_scenario("benchmark2d", {})
    keys = {_key(s) for s in (
        base, load_scenario("benchmark2d", {"Q": [10.0, 1.0]}),
        load_scenario("benchmark2d", {"split": "initial"}),         # A0 = A(x0), g0 = B(x0)
        load_scenario("benchmark2d", {"n_terms": 4}),
        load_scenario("benchmark2d", {"discrete": True}))}
    assert len(keys) == 5
    # keys the design does not read: the same design (a declared split does not depend on x0)
    for sets in ({"pacing": "realtime", "kernel": "numpy"}, {"x0": [1.0, -0.9]},
                 {"sensor": {"noise_std": 0.1}}):
        same = load_scenario("benchmark2d", sets)
        assert _key(same) in keys, sets


def test_a_damaged_entry_is_forgotten_and_designed_anew(cache, tmp_path):
    sc = load_scenario("benchmark2d", {"tf": 0.5})
    run_scenario(sc, tmp_path / "a.npz")
    (entry,) = cache.glob("*.npz")
    data = bytearray(entry.read_bytes())
    data[len(data) // 2] ^= 0xFF
    entry.write_bytes(bytes(data))
    again = run_scenario(sc, tmp_path / "b.npz")
    assert not again.design_cached
    gain_table.load(tmp_path / "b.npz")                   # a whole table
    assert entry.read_bytes() == (tmp_path / "b.npz").read_bytes()   # the entry made anew


def test_the_cache_can_be_turned_off(monkeypatch, tmp_path):
    monkeypatch.setenv(design_cache.ENV, "off")
    sc = load_scenario("benchmark2d", {"tf": 0.5})
    assert not run_scenario(sc, tmp_path / "a.npz").design_cached
    assert not run_scenario(sc, tmp_path / "b.npz").design_cached

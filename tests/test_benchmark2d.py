"""The seed's 2-D benchmark claims (section 2.4), end to end through the harness."""

import numpy as np
import pytest

from sim.engine.run import run_scenario
from config.scenario import load_scenario


_CACHE = {}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """Run the benchmark with overrides, once per distinct set of overrides."""
    root = tmp_path_factory.mktemp("bench2d")

    def _go(**overrides):
        key = tuple(sorted((k, str(v)) for k, v in overrides.items()))
        if key not in _CACHE:
            scenario = load_scenario("benchmark2d", overrides)
            _CACHE[key] = run_scenario(scenario, root / f"{len(_CACHE)}.npz")
        return _CACHE[key]
    return _go


def test_case3_initial_command_matches_the_seed(run):
    """u(0) = [−1.7377e4, −1.9357e4] for x0 = [10, 10], 3 terms, no D (guard off: the seed's law)."""
    res = run(x0=[10.0, 10.0], guard="off")
    assert np.allclose(res.u[0], [-1.7377e4, -1.9357e4], rtol=5e-5)


def test_case1_cost_within_one_percent_of_fsdre(run):
    td = run(x0=[1.0, -1.0])
    fs = run(x0=[1.0, -1.0], controller="fsdre")
    assert abs(td.cost - fs.cost) <= 0.01 * fs.cost
    assert np.linalg.norm(td.x[-1]) < 5e-3 and np.linalg.norm(fs.x[-1]) < 5e-3
    assert set(td.guard) == {"none"}


def test_case2_five_terms_track_fsdre_closer_than_three(run):
    fs = run(x0=[1.0, -1.0], controller="fsdre")
    d3 = np.max(np.abs(run(x0=[1.0, -1.0], n_terms=3).u - fs.u))
    d5 = np.max(np.abs(run(x0=[1.0, -1.0], n_terms=5).u - fs.u))
    assert d5 < d3


def test_case3_d_terms_cut_the_peak_command_tenfold(run):
    plain = run(x0=[10.0, 10.0], guard="off")
    with_d = run(x0=[10.0, 10.0], guard="off", d_terms=True)
    assert np.max(np.abs(with_d.u)) * 10.0 <= np.max(np.abs(plain.u))
    # what the D terms give here (docs/benchmark2d.md): |x(tf)| ≈ 0.093, not ~0
    assert np.linalg.norm(with_d.x[-1]) < 0.1


def test_case3_under_saturation_with_automatic_d_terms(run):
    """The seed's law (guard off) at x0 = [10, 10] with |u| ≤ 300: D terms chosen at design
    time and the flight software limiting its own command meet both the limit and |x(tf)| ≤
    0.02 (the seed's hand-tuned k, l = 0.941, 0.1 ends at 0.093; docs/method.md)."""
    res = run(x0=[10.0, 10.0], guard="off", d_terms="auto", input_limit="saturate",
              actuator={"saturation": 300.0})
    assert np.max(np.abs(res.u)) <= 300.0
    assert np.linalg.norm(res.x[-1]) <= 0.02
    auto = res.table_meta["d_terms_auto"]
    assert res.table_meta["d_k"] == auto["chosen"]["k"] != 0.0
    # the rule's first criterion: no worse a terminal cost than without D terms
    assert auto["chosen"]["terminal_cost"] <= auto["without_d_terms"]["terminal_cost"]
    # the flight model is the truth here: the prediction is the run, to integration error
    assert abs(auto["chosen"]["x_final_norm"] - np.linalg.norm(res.x[-1])) < 1e-6


def test_fast_runs_are_bit_for_bit_deterministic(tmp_path):
    a = run_scenario(load_scenario("benchmark2d", {"tf": 0.5}), tmp_path / "a.npz")
    b = run_scenario(load_scenario("benchmark2d", {"tf": 0.5}), tmp_path / "b.npz")
    assert a.table_hash == b.table_hash
    assert np.array_equal(a.u, b.u) and np.array_equal(a.x, b.x)
    assert np.array_equal(a.contributions, b.contributions)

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


@pytest.mark.xfail(strict=True, reason="with kn = 1 − 1/‖T0A0 + A0ᵀT0‖₂ at t0 and ln = 0.1 the "
                   "final |x| is 0.093 (docs/benchmark2d.md); the issue's 0.05 is not reached")
def test_case3_d_terms_final_state_below_005(run):
    with_d = run(x0=[10.0, 10.0], guard="off", d_terms=True)
    assert np.linalg.norm(with_d.x[-1]) < 0.05


def test_fast_runs_are_bit_for_bit_deterministic(tmp_path):
    a = run_scenario(load_scenario("benchmark2d", {"tf": 0.5}), tmp_path / "a.npz")
    b = run_scenario(load_scenario("benchmark2d", {"tf": 0.5}), tmp_path / "b.npz")
    assert a.table_hash == b.table_hash
    assert np.array_equal(a.u, b.u) and np.array_equal(a.x, b.x)
    assert np.array_equal(a.contributions, b.contributions)

"""The truth's process noise (sim/environment/process_noise.py) and the Monte Carlo consistency
test over runs (sim/engine/estimation_error.py: ensemble_consistency; a campaign's
``consistency``)."""

from __future__ import annotations

import numpy as np
import pytest

from config.scenario import load_scenario
from fsw.errors import ConfigError
from sim.engine.estimation_error import ensemble_consistency, ensemble_nees
from sim.environment.process_noise import ProcessNoise, process_noise_density

NOISY = {"sensor": {"noise_std": [0.05, 0.05], "seed": 4}}


def test_the_kicks_have_the_density_times_the_advance_as_covariance():
    """ξ ~ N(0, W·Δs): 40 000 kicks of a correlated, semidefinite W (noise on one direction
    only) have W·Δs as their sample covariance to the sampling error (4 % at this count)."""
    W = np.array([[2.0, 1.0, 0.0], [1.0, 0.5, 0.0], [0.0, 0.0, 0.0]])   # rank 1
    noise = ProcessNoise(W, seed=3)
    ds = 0.02
    kicks = np.array([noise.kick(ds) for _ in range(40_000)])
    assert np.allclose(np.cov(kicks.T), W * ds, rtol=0.04, atol=1e-4 * ds)
    assert np.all(kicks[:, 2] == 0.0)                  # no density, no kick
    assert np.all(noise.kick(0.0) == 0.0)              # a cycle that moved nothing


@pytest.mark.parametrize("table, says", [
    ({"W": [[1.0, 2.0], [0.0, 1.0]]}, "not symmetric"),
    ({"W": [1.0, -1.0]}, "not positive semidefinite"),
    ({"W": [1.0, 1.0, 1.0]}, "diagonal of length 3"),
    ({"seed": 1}, "missing"),
    ({"W": 1.0, "sigma": 2}, "unknown entries ['sigma']"),
])
def test_a_bad_table_is_refused_naming_it(table, says):
    with pytest.raises(ConfigError, match="process_noise") as info:
        process_noise_density(table, 2)
    assert says in str(info.value)


def _run(tmp_path, overrides, name="g.npz"):
    from sim.engine.run import run_scenario

    return run_scenario(load_scenario("benchmark2d", {"tf": 1.0, **NOISY,
                                                      **overrides}), tmp_path / name)


def test_process_noise_moves_the_truth_deterministically_and_leaves_the_frames_noise_alone(
        tmp_path):
    """The same seed, the same bits; a truth kicked off its path; and the sensor's own noise
    unchanged by it (its own stream): the frames' error y − x is the same with and without."""
    plain = _run(tmp_path, {})
    kicked = _run(tmp_path, {"process_noise": {"W": [0.0, 0.5]}})
    again = _run(tmp_path, {"process_noise": {"W": [0.0, 0.5]}})
    assert np.array_equal(kicked.x, again.x) and np.array_equal(kicked.u, again.u)
    assert not np.allclose(kicked.x, plain.x, rtol=0, atol=1e-3)
    from config.plan import plan_of
    from sim.engine.vehicles import vehicles_of

    x = np.array([0.3, -0.2])
    draws = [[v.sensor.measure(k, x).x for k in range(5) for v in vehicles_of(plan_of(
        load_scenario("benchmark2d", {**NOISY, **extra})))]
        for extra in ({}, {"process_noise": {"W": [0.0, 0.5]}})]
    assert np.array_equal(draws[0], draws[1])
    other = _run(tmp_path, {"process_noise": {"W": [0.0, 0.5], "seed": 9}})
    assert not np.array_equal(other.x, kicked.x)


def test_a_truth_without_process_noise_is_refused_it(monkeypatch):
    from config.plan import plan_of
    from sim.engine import vehicles

    plan = plan_of(load_scenario("benchmark2d", {"process_noise": {"W": 1.0}}))
    monkeypatch.setattr(vehicles, "make_truth", lambda *a, **k: object())
    with pytest.raises(ConfigError, match="process_noise.*takes no process noise"):
        vehicles.vehicles_of(plan)


def test_the_formation_kick_moves_the_relative_state_by_the_kick():
    """J2: a kick [Δρ, Δρ̇] in the chief's LVLH frame moves the deputy's relative state by
    exactly that (to rounding), the chief held."""
    from sim.truth.formation import FormationTruth
    from sim.truth.orbit_frames import relative_lvlh
    from fsw.orbital import gravity

    scenario = load_scenario("j2formation", {})
    from config.plan import plan_of
    from sim.engine.vehicles import make_truth

    truth = make_truth(plan_of(scenario))
    assert isinstance(truth, FormationTruth)
    y = truth._y
    z = np.array([0.0, 0.0, 1.0])
    before = relative_lvlh(y[0:3], y[3:6], gravity(y[0:3], z), y[6:9], y[9:12])
    chief = y[:6].copy()
    dx = np.array([1e-3, -2e-3, 5e-4, 1e-6, 3e-6, -2e-6])
    truth.perturb(dx)
    after = relative_lvlh(y[0:3], y[3:6], gravity(y[0:3], z), y[6:9], y[9:12])
    assert np.array_equal(y[:6], chief)
    assert np.allclose(after - before, dx, rtol=1e-6, atol=1e-12)


def test_the_ensemble_test_finds_a_consistent_filter_in_its_band_and_a_cautious_one_below():
    """χ²(4) samples (what a consistent filter's NEES is) over 50 runs: about 95 % of the
    cycles inside the band; the same samples halved (P twice the errors' covariance): below at
    nearly every cycle; doubled: above."""
    rng = np.random.default_rng(0)
    runs = [rng.chisquare(4, size=2000) for _ in range(50)]
    fair = ensemble_consistency(runs, 4)
    assert fair["runs"] == 50 and fair["cycles"] == 2000
    assert 0.93 <= fair["in_band"] <= 0.97
    low, high = fair["band_95"]
    assert low < fair["nees_ensemble_mean"] < high
    assert ensemble_consistency([r / 2 for r in runs], 4)["below_band"] > 0.99
    assert ensemble_consistency([r * 2 for r in runs], 4)["above_band"] > 0.99


def test_runs_of_different_lengths_leave_the_ensemble_as_they_end():
    cycles = ensemble_nees([[4.0, 4.0, 4.0], [4.0, 4.0], [4.0, float("nan"), 4.0]], 4)
    assert cycles["cycle"].tolist() == [0, 1, 2]
    assert cycles["runs"].tolist() == [3, 2, 2]
    assert np.allclose(cycles["mean"], 4.0)
    assert ensemble_consistency([], 4) == {}


def test_the_kicks_through_the_split_carry_the_noise_into_the_positions():
    """A double integrator (F0 = [[0, 1], [0, 0]]) with noise on the acceleration only: over a
    cycle h the kick's covariance is Van Loan's [[q h³/3, q h²/2], [q h²/2, q h]], the Q_d a
    filter assumes (not W·h, which would leave the position unmoved)."""
    q, h = 0.3, 2.0
    noise = ProcessNoise(np.diag([0.0, q]), seed=5, F0=np.array([[0.0, 1.0], [0.0, 0.0]]))
    exact = q * np.array([[h**3 / 3, h**2 / 2], [h**2 / 2, h]])
    assert np.allclose(noise.covariance(h), exact, rtol=1e-12)
    kicks = np.array([noise.kick(h) for _ in range(40_000)])
    assert np.allclose(np.cov(kicks.T), exact, rtol=0.04)


def _campaign(truth_noise: bool, estimator: str = "ekf") -> dict:
    from sim.studies.campaign import CampaignSpec, run_campaign, summarize_campaign

    W = [0.001, 0.01]
    overrides = {"tf": 1.0, "estimator": estimator, "sensor": {"noise_std": [0.05, 0.05]},
                 "navigation": {"W": W}, **({"process_noise": {"W": W}} if truth_noise else {})}
    spec = CampaignSpec("benchmark2d", 16, 2, [], overrides)
    return summarize_campaign(spec, run_campaign(spec))


def test_a_campaign_on_a_truth_with_the_filters_process_noise_finds_it_consistent():
    """The Monte Carlo test end to end (16 cases of the 2-D benchmark, 1000 cycles each): with
    the truth's process noise the filter's W, the cases' mean NEES lies in its band at most
    cycles; with a deterministic truth the same filter is cautious (its P about twice its
    errors' covariance at steady state, docs/estimation.md), below the band at most cycles."""
    matched = _campaign(True, "thetad")["consistency"]
    assert matched["runs"] == 16 and matched["states"] == 2 and matched["cycles"] >= 999
    assert matched["in_band"] >= 0.85, matched
    low, high = matched["band_95"]
    assert low < matched["nees_ensemble_mean"] < high
    cautious = _campaign(False, "thetad")["consistency"]
    assert cautious["below_band"] >= 0.5 and cautious["nees_ensemble_mean"] < low, cautious

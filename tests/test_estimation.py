"""The estimator stage (fsw/estimation, docs/estimation.md): the Kalman filter's steps against an
independent computation, the EKF's linear limit, the navigation settings, and the RLV flown on
its estimate with a noisy sensor."""

from __future__ import annotations

import numpy as np
import pytest

from config.plan import plan_of
from config.scenario import load_scenario
from fsw.errors import ConfigError
from fsw.estimation.base import NavigationSettings
from fsw.estimation.ekf import ExtendedKalman
from fsw.estimation.kalman import LinearKalman, discretized
from fsw.plant import Plant
from sim.engine.run import run_scenario

NOISE = "sensor={noise_std=[1.0, 0.002, 2.0, 0.002], seed=3}"


class DoubleIntegrator(Plant):
    """ẍ = u: the linear plant whose discretization is known in closed form."""

    name = "double_integrator"
    state_names, state_units = ("p", "v"), ("m", "m/s")
    control_names, control_units = ("a",), ("m/s^2",)

    def f(self, x):
        return np.array([x[1], 0.0])

    def A(self, x):
        return np.array([[0.0, 1.0], [0.0, 0.0]])

    def B(self, x):
        return np.array([[0.0], [1.0]])


def _settings(q=0.3, r=(0.04, 0.01), substeps=4):
    return NavigationSettings(x0=np.array([1.0, -0.5]), P0=np.diag([0.5, 0.2]),
                              W=np.diag([0.0, q]), V=np.diag(r), H=np.eye(2), substeps=substeps)


def test_the_discretization_is_the_closed_form_of_the_double_integrator():
    h, q = 0.1, 0.3
    phi, gamma, q_d = discretized(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]),
                                  np.diag([0.0, q]), h)
    assert np.allclose(phi, [[1.0, h], [0.0, 1.0]], rtol=0, atol=1e-15)
    assert np.allclose(gamma, [[h * h / 2], [h]], rtol=1e-13, atol=0)
    assert np.allclose(q_d, q * np.array([[h ** 3 / 3, h ** 2 / 2], [h ** 2 / 2, h]]),
                       rtol=1e-12, atol=0)


def _independent_kalman(settings, ys, us, h, q):
    """The continuous-discrete Kalman filter of the double integrator written out by hand: the
    closed-form Φ, Γ, Q_d and the update with an explicit inverse (no code shared)."""
    phi = np.array([[1.0, h], [0.0, 1.0]])
    gamma = np.array([h * h / 2, h])
    q_d = q * np.array([[h ** 3 / 3, h ** 2 / 2], [h ** 2 / 2, h]])
    x, p = settings.x0.copy(), settings.P0.copy()
    out = []
    for k, y in enumerate(ys):
        if k:
            x = phi @ x + gamma * us[k - 1]
            p = phi @ p @ phi.T + q_d
        gain = p @ np.linalg.inv(p + settings.V)
        x = x + gain @ (y - x)
        p = (np.eye(2) - gain) @ p
        out.append((x.copy(), p.copy()))
    return out


def test_the_linear_kalman_filter_is_the_independent_computation_to_1e_10():
    rng = np.random.default_rng(7)
    h, q = 0.1, 0.3
    settings = _settings(q)
    ys = rng.normal(size=(60, 2))
    us = rng.normal(size=60)
    reference = _independent_kalman(settings, ys, us, h, q)
    kf = LinearKalman([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], settings)
    for k, (y, (x_ref, p_ref)) in enumerate(zip(ys, reference)):
        est = kf.step(y, k * h, [us[k - 1]] if k else [0.0])
        assert np.allclose(est.x, x_ref, rtol=1e-10, atol=1e-12)
        assert np.allclose(est.P, p_ref, rtol=1e-10, atol=1e-14)


def test_the_ekf_on_a_linear_plant_is_the_kalman_filter_up_to_its_rk4_mean():
    """F by central differences of a linear model is F to the difference's rounding (~1e-10
    relative at its 1e-6 step), so P is the Kalman filter's to that; x̂ would differ by RK4's
    propagation of the mean, which is exact for the double integrator (measured: |Δx̂| ≤ 1e-11,
    ΔP ≤ 1e-10 relative over 60 cycles)."""
    rng = np.random.default_rng(8)
    h = 0.1
    settings = _settings()
    kf = LinearKalman([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], settings)
    ekf = ExtendedKalman(DoubleIntegrator(), settings)
    for k in range(60):
        y, u = rng.normal(size=2), [float(rng.normal())]
        a, b = kf.step(y, k * h, u), ekf.step(y, k * h, u)
        assert np.allclose(b.x, a.x, rtol=0, atol=1e-10)
        assert np.allclose(b.P, a.P, rtol=1e-9, atol=1e-15)


def test_an_unusable_frame_is_predicted_through_and_says_so():
    ekf = ExtendedKalman(DoubleIntegrator(), _settings())
    first = ekf.step(np.array([1.0, -0.5]), 0.0, [0.0])
    through = ekf.step(None, 0.1, [0.0])
    assert first.updated and not through.updated and np.isnan(through.innovation).all()
    assert np.trace(through.P) > np.trace(first.P)             # the covariance grows


def test_the_navigation_defaults_come_from_the_sensor_and_bad_entries_are_named():
    plan = plan_of(load_scenario("rlv", {"estimator": "ekf", "sensor": {
        "noise_std": [1.0, 0.002, 2.0, 0.002]}}))
    nav = plan.navigation
    assert np.allclose(np.diag(nav.V), [1.0, 0.002 ** 2, 4.0, 0.002 ** 2])
    assert np.array_equal(nav.P0, nav.V) and np.allclose(nav.W, nav.V / 20000.0)
    assert plan_of(load_scenario("rlv", {})).navigation is None
    for sets, words in (({}, "navigation.V': the sensor declares no noise"),
                        ({"navigation": {"Q": 1.0}}, r"unknown entries \['Q'\]"),
                        ({"navigation": {"V": [1.0, -1.0, 1.0, 1.0]}}, "not positive definite"),
                        ({"navigation": {"V": 1.0, "substeps": 0}}, "navigation.substeps")):
        with pytest.raises(ConfigError, match=words):
            plan_of(load_scenario("rlv", {"estimator": "ekf", **sets}))
    with pytest.raises(ConfigError, match="flies one vehicle"):
        plan_of(load_scenario("consensus", {"estimator": "ekf", "navigation": {"V": 1.0}}))
    with pytest.raises(ConfigError, match="prepares its flight-model state from the frame"):
        plan_of(load_scenario("j2formation", {"estimator": "ekf"}))     # V: not the sensor's


@pytest.mark.slow
def test_the_rlv_flies_on_the_ekf_estimate_through_a_noisy_sensor(tmp_path):
    """RLV, 50 Hz, the modest sensor: on the raw frames θ-D's J is ~23× its noise-free J and
    its max |α̇| 15 rad/s; on the EKF's estimate it lands with J ≤ 1.5× and |α̇| ≤ 1 rad/s."""
    from config.scenario import parse_override

    noisy = dict([parse_override(NOISE)])
    clean = run_scenario(load_scenario("rlv", {}), tmp_path / "g.npz")
    flown = run_scenario(load_scenario("rlv", {**noisy, "estimator": "ekf"}), tmp_path / "g.npz",
                         design=False)
    assert flown.outcome["touchdown"]["ok"] if "touchdown" in flown.outcome else flown.outcome["ok"]
    assert flown.cost <= 1.5 * clean.cost
    assert np.max(np.abs(flown.u)) <= 1.0
    est = flown.estimation
    assert est["estimator"] == "ekf" and est["frames_used"] == est["cycles"]
    assert est["rms_error"]["h"] < 2.0 / 5                 # the sensor's 2 ft, filtered


def test_a_log_flown_on_the_ekf_estimate_verifies_bit_for_bit(tmp_path):
    """thetad verify rebuilds the flight software with its estimator and feeds it the logged
    raw frames: the estimator runs again, and every estimate and every command is the logged
    one to the bit; an estimate that is not the one flown is a mismatch, named."""
    from config.scenario import parse_override
    from replay.log_reader import read_log
    from replay.verify import verify_log

    scenario = load_scenario("rlv", {**dict([parse_override(NOISE)]), "estimator": "ekf",
                                     "t_max": 4.0})
    run_scenario(scenario, tmp_path / "g.npz", log_path=tmp_path / "ekf.mcap")
    log = read_log(tmp_path / "ekf.mcap")
    compared, mismatch, details = verify_log(log)
    assert mismatch is None and compared == 200 and details["estimates_compared"] == 200
    logged = log.messages["/fsw/estimate"]                  # every cycle's estimate, its P
    assert len(logged) == 200 and logged[0]["updated"]
    assert list(logged[0]["x"]) == list(scenario.plant.state_names)
    assert np.array(logged[0]["P"]).shape == (4, 4)
    assert logged[0]["sigma"]["h"] == pytest.approx(np.sqrt(logged[0]["P"][2][2]))
    from replay.plots import plot_logs                      # the error inside its ±3σ band
    figures = plot_logs([log], tmp_path / "figs")
    assert any(p.name.endswith("_estimate.png") for p in figures)
    assert any(p.name.endswith("_consistency.png") for p in figures)   # NEES, its band
    logged[57]["x"]["h"] += 1e-9                            # an estimate not the one flown
    _, mismatch, _ = verify_log(log)
    assert mismatch is not None and (mismatch.cycle, mismatch.field) == (57, "x_hat.h")


def test_the_sdre_filter_on_a_linear_plant_is_the_kalman_filter():
    """Frozen at the estimate, a linear plant's SDC matrices are the plant's: the SDRE filter's
    zero-order-hold propagation is the Kalman filter's, to rounding."""
    from fsw.estimation.sdre_filter import SdreFilter

    rng = np.random.default_rng(9)
    settings = _settings()
    kf = LinearKalman([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], settings)
    sdre = SdreFilter(DoubleIntegrator(), settings)
    for k in range(60):
        y, u = rng.normal(size=2), [float(rng.normal())]
        a, b = kf.step(y, k * 0.1, u), sdre.step(y, k * 0.1, u)
        assert np.allclose(b.x, a.x, rtol=1e-13, atol=1e-14)
        assert np.allclose(b.P, a.P, rtol=1e-13, atol=1e-16)


def test_a_campaign_row_carries_its_estimation_error():
    from sim.studies.outcomes import estimation_figures, key_outcomes

    summary = {"cost": 1.0, "u_max_abs": [0.5], "outcome_kind": "final_state",
               "final_state_norm": 0.1,
               "estimation": {"rms_error": {"v": 0.1, "h": 0.2}, "nees_mean": 3.9}}
    assert estimation_figures(summary) == {"rms_err_v": 0.1, "rms_err_h": 0.2, "nees_mean": 3.9}
    assert key_outcomes(summary)["rms_err_h"] == 0.2
    assert estimation_figures({"cost": 1.0}) == {}


def test_the_run_summary_has_an_estimator_row(capsys, tmp_path):
    from sim.app.main import main

    assert main(["run", "rlv", "--set", "t_max=1", "--set", 'estimator="ekf"', "--set",
                 "sensor={noise_std=[1.0, 0.002, 2.0, 0.002]}", "--no-log", "--out-dir",
                 str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "ekf: RMS error v" in out and "mean NEES" in out and "frames used 50 of 50" in out


def test_the_first_usable_frame_at_an_unusable_frames_time_is_used():
    """A sensor's start-up (delay, dropout): invalid frames, then the first valid one at a time
    the estimator has stepped to already. It is used (an update at h = 0); one estimate a
    tick; a P0 that is not positive definite is refused."""
    from config.assembly import build_executive
    from fsw.interfaces import SensorFrame
    from sim.engine.run import design_for

    sc = load_scenario("benchmark2d", {"estimator": "ekf", "sensor": {"noise_std": 0.01}})
    ex = build_executive(plan_of(sc), design_for(sc))
    x0 = np.array([1.0, -1.0])
    ex.tick(SensorFrame(0, x0, False))
    ex.tick(SensorFrame(0, x0 + 0.01, True))
    ex.tick(SensorFrame(1_000_000, x0, True))
    flags = [e.updated for e in ex.fsw.estimates]
    assert flags == [False, True, True]
    with pytest.raises(ConfigError, match="navigation.P0': not positive definite"):
        plan_of(load_scenario("benchmark2d", {"estimator": "ekf", "sensor": {"noise_std": 0.01},
                                              "navigation": {"P0": 0.0}}))

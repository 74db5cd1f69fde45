"""The θ-D filter (fsw/estimation/thetad_filter.py, filter_table.py) and its reference, the
finite-horizon SDRE filter (fsdre_filter.py): the exact linear limit against an independent
Kalman filter, the series on a nonlinear plant, the settings, and the RLV flown on them."""

from __future__ import annotations

import numpy as np
import pytest

from config.plan import plan_of
from config.scenario import load_scenario
from fsw.errors import ConfigError
from fsw.estimation.base import NavigationSettings
from fsw.estimation.filter_table import design_filter_table
from fsw.estimation.fsdre_filter import FsdreFilter
from fsw.estimation.kalman import LinearKalman
from fsw.estimation.thetad_filter import ThetaDFilter
from tests.test_estimation import NOISE, DoubleIntegrator, _independent_kalman

H_STEP = 0.1


def _settings(rows=80, q=0.3, r=(0.04, 0.01), **extra):
    return NavigationSettings(x0=np.array([1.0, -0.5]), P0=np.diag([0.5, 0.2]),
                              W=np.diag([0.0, q]), V=np.diag(r), H=np.eye(2), h=H_STEP,
                              rows=rows, **extra)


SPLIT = np.array([[0.0, 1.0], [0.0, 0.0]])


@pytest.mark.parametrize("kernel", ["numpy", "numba"])
def test_on_a_linear_plant_the_thetad_filter_is_the_kalman_filter_to_1e_10(kernel):
    """ΔF = 0: every series term vanishes and the table's rows are the Kalman filter's a-priori
    covariances; x̂ and P against the hand-written filter (no code shared) to 1e-10, by the
    readable path and by its compiled twin."""
    rng = np.random.default_rng(11)
    settings = _settings(80, kernel=kernel)
    ys, us = rng.normal(size=(60, 2)), rng.normal(size=60)
    reference = _independent_kalman(settings, ys, us, H_STEP, 0.3)
    flt = ThetaDFilter(DoubleIntegrator(), settings, SPLIT)
    for k, (y, (x_ref, p_ref)) in enumerate(zip(ys, reference)):
        est = flt.step(y, k * H_STEP, [us[k - 1]] if k else [0.0])
        assert np.allclose(est.x, x_ref, rtol=1e-10, atol=1e-12), k
        assert np.allclose(est.P, p_ref, rtol=1e-10, atol=1e-14), k
    assert flt.terms_used == 3                 # the series ran: its terms are zero

def test_the_table_converges_to_the_steady_state_and_holds_it():
    table = design_filter_table(SPLIT, np.diag([0.0, 0.3]), np.diag([0.04, 0.01]), np.eye(2),
                                np.diag([0.5, 0.2]), H_STEP, 10_000)
    assert table.converged and table.rows < 10_000
    last, before = table.p0[-1], table.p0[-2]
    assert np.linalg.norm(last - before) <= 1e-13 * np.linalg.norm(last)
    assert table.usable.all()


def test_the_fsdre_filter_on_a_linear_plant_is_the_kalman_filter():
    """Frozen at the estimate, a linear plant is its own split: the recursion re-solved from P0
    (closed form) is the filter's own recursion."""
    rng = np.random.default_rng(12)
    settings = _settings()
    kf = LinearKalman(SPLIT, [[0.0], [1.0]], settings)
    fsdre = FsdreFilter(DoubleIntegrator(), settings)
    for k in range(60):
        y, u = rng.normal(size=2), [float(rng.normal())]
        a, b = kf.step(y, k * H_STEP, u), fsdre.step(y, k * H_STEP, u)
        assert np.allclose(b.x, a.x, rtol=1e-9, atol=1e-11), k
        assert np.allclose(b.P, a.P, rtol=1e-9, atol=1e-13), k


class Pendulum(DoubleIntegrator):
    """θ̈ = −sin θ + u: SDC A(x) = [[0, 1], [−sin θ / θ, 0]], a state-dependent part."""

    name = "pendulum"

    def f(self, x):
        return np.array([x[1], -np.sin(x[0])])

    def A(self, x):
        s = 1.0 if x[0] == 0.0 else np.sin(x[0]) / x[0]
        return np.array([[0.0, 1.0], [-s, 0.0]])


def test_on_a_nonlinear_plant_the_series_moves_the_covariance_toward_the_frozen_recursion():
    """About the split A(0) the table alone is the linear filter's; at a state far from it the
    series terms move P⁻ toward the filter of the model frozen there (the FSDRE filter's P⁻,
    the recursion re-solved at that state), and with the guard each term is smaller than the
    one before."""
    split = Pendulum().A(np.zeros(2))
    settings = _settings(rows=400, q=0.05)
    x = np.array([1.2, 0.0])
    thetad = ThetaDFilter(Pendulum(), settings, split)
    one = ThetaDFilter(Pendulum(), NavigationSettings(**{**settings.__dict__, "n_terms": 1}),
                       split)
    fsdre = FsdreFilter(Pendulum(), settings)
    from fsw.estimation.thetad_filter import frozen_hold
    phi, _ = frozen_hold(Pendulum(), x, H_STEP)
    row = 30
    p_series, p_table = thetad.covariance(row, phi), one.covariance(row, phi)
    assert thetad.terms_used >= 2
    fsdre._steps = row - 1
    _, p_frozen = fsdre.propagated(x, None, np.zeros(1), H_STEP)
    assert np.linalg.norm(p_series - p_frozen) < np.linalg.norm(p_table - p_frozen)
    np.linalg.cholesky(p_series)


def test_the_settings_name_a_bad_entry():
    base = {"estimator": "thetad", "sensor": {"noise_std": [1.0, 0.002, 2.0, 0.002]}}
    plan = plan_of(load_scenario("rlv", base))
    nav = plan.navigation
    assert nav.h == pytest.approx(300.0 * np.cos(np.radians(-30.0)) / 50.0)   # dX/dt · period
    assert nav.rows == plan.clock.cycles + 1 and nav.n_terms == 3
    assert plan_of(load_scenario("benchmark2d", {"estimator": "thetad", "navigation": {
        "V": 0.01}})).navigation.h == pytest.approx(plan_of(load_scenario(
            "benchmark2d", {})).clock.period_s)
    for sets, words in (({"n_terms": 0}, "navigation.n_terms"),
                        ({"guard": "hold"}, "navigation.guard"),
                        ({"h": -1.0}, "navigation.h")):
        with pytest.raises(ConfigError, match=words):
            plan_of(load_scenario("rlv", {**base, "navigation": sets}))
    with pytest.raises(ConfigError, match="navigation.n_terms': only the θ-D filter reads it"):
        plan_of(load_scenario("rlv", {**base, "estimator": "ekf", "navigation": {"n_terms": 2}}))


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["thetad", "fsdre"])
def test_the_rlv_lands_on_the_thetad_filter_through_a_noisy_sensor(tmp_path, controller):
    """RLV, 50 Hz, the modest sensor, every state measured: on the θ-D filter's estimate the
    θ-D law lands with J ≤ 1.5× its noise-free J and max |α̇| ≤ 1 rad/s; the FSDRE law lands."""
    from config.scenario import parse_override

    noisy = dict([parse_override(NOISE)])
    sets = {"controller": controller}
    clean = run_scenario_of(load_scenario("rlv", sets), tmp_path / "c.npz")
    flown = run_scenario_of(load_scenario("rlv", {**sets, **noisy, "estimator": "thetad"}),
                            tmp_path / "c.npz", design=False)
    assert flown.outcome["touchdown"]["ok"]
    if controller == "thetad":
        assert flown.cost <= 1.5 * clean.cost and np.max(np.abs(flown.u)) <= 1.0
    est = flown.estimation
    assert est["estimator"] == "thetad" and est["frames_used"] == est["cycles"]
    assert est["rms_error"]["h"] < 2.0 / 5


def run_scenario_of(scenario, gains, design=True):
    from sim.engine.run import run_scenario

    return run_scenario(scenario, gains, design=design)


def test_a_log_flown_on_the_thetad_filter_verifies_bit_for_bit(tmp_path):
    from config.scenario import parse_override
    from replay.log_reader import read_log
    from replay.verify import verify_log

    scenario = load_scenario("rlv", {**dict([parse_override(NOISE)]), "estimator": "thetad",
                                     "t_max": 2.0})
    from sim.engine.run import run_scenario

    run_scenario(scenario, tmp_path / "g.npz", log_path=tmp_path / "f.mcap")
    compared, mismatch, details = verify_log(read_log(tmp_path / "f.mcap"))
    assert mismatch is None and compared == 100 and details["estimates_compared"] == 100


def test_a_partial_measurement_reads_only_its_states_and_names_the_rest_unmeasured():
    """``navigation.measured``: H is those rows of I, V their noise; the frame's other entries
    are never read (a frame with garbage there gives the same estimate) and the innovation is
    NaN at them."""
    plan = plan_of(load_scenario("rlv", {"estimator": "thetad", "sensor": {
        "noise_std": [1.0, 0.002, 2.0, 0.002]}, "navigation": {"measured": ["h", "v"]}}))
    nav = plan.navigation
    assert nav.measured == (0, 2) and np.array_equal(nav.H, np.eye(4)[[0, 2]])
    assert np.allclose(np.diag(nav.V), [1.0, 4.0]) and nav.P0.shape == (4, 4)
    split = plan.plant.A(plan.scenario.x0)
    a, b = (ThetaDFilter(plan.plant, nav, split) for _ in range(2))
    rng = np.random.default_rng(5)
    x = plan.scenario.x0
    for k in range(20):
        y = x + rng.normal(size=4) * [1.0, 0.002, 2.0, 0.002]
        garbage = y.copy()
        garbage[[1, 3]] = rng.normal(size=2) * 1e3
        ea, eb = a.step(y, k * nav.h, [0.0]), b.step(garbage, k * nav.h, [0.0])
        assert np.array_equal(ea.x, eb.x) and np.array_equal(ea.P, eb.P)
        assert np.isnan(ea.innovation[[1, 3]]).all() and np.isfinite(ea.innovation[[0, 2]]).all()
    for sets, words in (({"measured": ["h", "q"]}, "navigation.measured"),
                        ({"measured": []}, "navigation.measured"),
                        ({"measured": ["h"], "V": [1.0, 1.0]}, "navigation.V")):
        with pytest.raises(ConfigError, match=words):
            plan_of(load_scenario("rlv", {"estimator": "thetad", "sensor": {
                "noise_std": [1.0, 0.002, 2.0, 0.002]}, "navigation": sets}))


@pytest.mark.slow
def test_the_rlv_lands_measuring_h_and_v_only(tmp_path):
    """A radar altimeter and air data: h and v measured, γ and α estimated from them."""
    from config.scenario import parse_override

    flown = run_scenario_of(load_scenario("rlv", {
        **dict([parse_override(NOISE)]), "estimator": "thetad",
        "navigation": {"measured": ["v", "h"]}}), tmp_path / "g.npz")
    assert flown.outcome["touchdown"]["ok"] and np.max(np.abs(flown.u)) <= 1.0
    assert flown.estimation["rms_error"]["gamma"] < 0.002       # under the unused γ noise


def test_the_thetad_filter_predicts_through_dropped_and_non_finite_frames(tmp_path):
    """A dropout and NaN frames (sensor faults): the filter predicts through each of them (its
    estimate marked not updated) and the run ends near the clean one."""
    fault = ('faults=[{kind="sensor_dropout", start_s=1.0, end_s=1.1}, '
             '{kind="sensor_nan", start_s=2.0, end_s=2.05}]')
    from config.scenario import parse_override

    sets = {"tf": 2.5, "estimator": "thetad", "sensor": {"noise_std": [0.01, 0.01], "seed": 1}}
    flown = run_scenario_of(load_scenario("benchmark2d", {**sets, **dict([parse_override(fault)])}),
                            tmp_path / "g.npz")
    est = flown.estimation
    assert est["cycles"] - est["frames_used"] == 150            # 0.1 s + 0.05 s at 1 kHz
    clean = run_scenario_of(load_scenario("benchmark2d", {"tf": 2.5}), tmp_path / "c.npz")
    assert abs(flown.cost - clean.cost) < 0.05 * clean.cost


def test_the_input_disturbed_plant_is_an_sdc_form_about_the_augmented_split():
    from fsw.estimation.augmented import InputDisturbed, augmented_split

    plant = load_scenario("rlv", {}).plant
    aug = InputDisturbed(plant)
    rng = np.random.default_rng(4)
    z = np.concatenate([plant_x0 := load_scenario("rlv", {}).x0, [0.01]])
    for _ in range(5):
        zz = z * (1 + 0.05 * rng.standard_normal(5))
        assert np.allclose(aug.A(zz) @ zz, aug.f(zz), rtol=1e-12, atol=1e-15)
        assert np.array_equal(aug.B(zz)[:4], plant.B(zz[:4])) and not aug.B(zz)[4:].any()
    split = augmented_split(plant.A(plant_x0), plant.B(plant_x0))
    assert np.array_equal(split, aug.A(np.concatenate([plant_x0, [0.0]])))


def test_the_disturbance_settings_are_checked_and_augment_the_filter():
    base = {"estimator": "thetad", "sensor": {"noise_std": [1.0, 0.002, 2.0, 0.002]}}
    nav = plan_of(load_scenario("rlv", {**base, "navigation": {"disturbance": {
        "P0": 1e-3, "W": 1e-9}}})).navigation
    assert nav.disturbance == 1 and nav.feedforward and nav.measured == (0, 1, 2, 3)
    assert nav.x0.shape == (5,) and nav.P0[4, 4] == 1e-3 and nav.W[4, 4] == 1e-9
    assert nav.H.shape == (4, 5) and not nav.H[:, 4].any()
    for table, words in (({}, "disturbance.P0' is required"), ({"P0": 1.0, "Q": 1},
                                                                r"unknown entries \['Q'\]"),
                         ({"P0": -1.0}, "not positive definite"),
                         ({"P0": 1.0, "feedforward": "yes"}, "feedforward")):
        with pytest.raises(ConfigError, match=words):
            plan_of(load_scenario("rlv", {**base, "navigation": {"disturbance": table}}))


def test_an_actuator_bias_is_added_after_the_limits():
    from sim.environment.actuators import ActuatorModel

    act = ActuatorModel.from_config(2, {"saturation": 1.0, "bias": [0.5, -0.25]})
    assert np.array_equal(act.apply(np.array([3.0, 0.1]), 10**7), [1.5, -0.15])
    with pytest.raises(ConfigError, match="actuator.bias"):
        ActuatorModel.from_config(2, {"bias": [1.0, float("nan")]})


@pytest.mark.slow
def test_an_unknown_actuator_bias_is_estimated_and_cancelled(tmp_path):
    """α̇ biased by 0.02 rad/s, unknown to the flight software: even with a perfect sensor the
    RLV misses its landing; on the θ-D filter with a disturbance state (fed forward) it lands,
    its estimate within 1 % of the bias, with J within 10 % of the unbiased run's."""
    from config.scenario import parse_override

    noisy = dict([parse_override(NOISE)])
    bias = {"actuator": {"bias": 0.02}}
    blind = run_scenario_of(load_scenario("rlv", bias), tmp_path / "g.npz")
    assert not blind.outcome["touchdown"]["ok"]
    nav = {"estimator": "thetad", **noisy}
    clean = run_scenario_of(load_scenario("rlv", nav), tmp_path / "g.npz", design=False)
    flown = run_scenario_of(load_scenario("rlv", {**nav, **bias, "navigation": {
        "disturbance": {"P0": 1e-3}}}), tmp_path / "g.npz", design=False)
    assert flown.outcome["touchdown"]["ok"] and flown.cost <= 1.1 * clean.cost
    d_hat = flown.estimation["disturbance"]["estimate"]["d_alpha_rate"]
    assert d_hat == pytest.approx(0.02, rel=0.01)


J2_NAV = {"sensor": {"noise_std": [1e-5] * 3 + [1e-8] * 3 + [0.0] * 6, "seed": 3},
          "navigation": {"V": [1e-10] * 3 + [1e-16] * 3, "W": [1e-14] * 3 + [1e-17] * 3}}


@pytest.mark.slow
def test_j2_flies_on_its_prepared_state_estimate_and_estimates_differential_drag(tmp_path):
    """J2 formation, 1 cm / 1 cm/s relative-state noise: on the θ-D filter (which reads the
    frame's prepared tracking error, the chief's context set by the frame) the tracking error at
    tf is under the raw frames' by half at least, with RMS errors within 10 % of the EKF's; an
    along-track 1e-9 km/s² the truth applies and the flight software is not told of is
    estimated within 10 % by a disturbance state."""
    raw = run_scenario_of(load_scenario("j2formation", {"sensor": J2_NAV["sensor"]}),
                          tmp_path / "g.npz")
    runs = {e: run_scenario_of(load_scenario("j2formation", {**J2_NAV, "estimator": e}),
                               tmp_path / "g.npz", design=False) for e in ("thetad", "ekf")}
    error = {k: r.outcome["tracking"]["position_error_m"] for k, r in runs.items()}
    assert error["thetad"] < 0.5 * raw.outcome["tracking"]["position_error_m"]
    for state, rms in runs["thetad"].estimation["rms_error"].items():
        assert rms <= 1.1 * runs["ekf"].estimation["rms_error"][state], state
    nav = {**J2_NAV["navigation"], "disturbance": {"P0": 1e-16}}
    disturbed = run_scenario_of(load_scenario("j2formation", {
        **J2_NAV, "navigation": nav, "estimator": "thetad",
        "truth_params": {**load_scenario("j2formation", {}).cfg.truth_params,
                         "disturbance": [0.0, 1e-9, 0.0]}}), tmp_path / "g.npz", design=False)
    d_hat = disturbed.estimation["disturbance"]["estimate"]["d_uy"]
    assert d_hat == pytest.approx(1e-9, rel=0.1)
    assert disturbed.outcome["tracking"]["position_error_m"] < 2 * error["thetad"]


def test_a_sweep_reports_each_case_estimation_error_and_nees(tmp_path, capsys):
    import json

    from sim.app.main import main

    out = tmp_path / "sweep"
    assert main(["sweep", "benchmark2d", "--vary", "x0[0]=0.5:1.5:2", "--set", "tf=0.5",
                 "--set", 'estimator="thetad"', "--set", "sensor={noise_std=[0.01, 0.01], seed=1}",
                 "--out", str(out)]) == 0
    cases = json.loads((out / "sweep.json").read_text())["cases"]
    assert len(cases) == 2 and all({"rms_err_x1", "rms_err_x2", "nees_mean"} <= set(c)
                                   for c in cases)
    assert all(0 < c["rms_err_x1"] < 0.01 for c in cases)      # under the sensor's 0.01
    printed = capsys.readouterr().out
    assert "nees_mean" in printed and "rms_err_x1" not in printed


def test_with_a_partial_measurement_only_the_measured_entries_must_be_finite():
    """The flight software never reads the frame's unmeasured entries: NaN there leaves the
    frame usable (its estimate updated); NaN in a measured one makes it invalid, as before."""
    from config.assembly import build_executive
    from fsw.interfaces import SensorFrame
    from sim.engine.run import design_for

    sc = load_scenario("rlv", {"estimator": "thetad", "t_max": 1.0, "sensor": {
        "noise_std": [1.0, 0.002, 2.0, 0.002]}, "navigation": {"measured": ["v", "h"]}})
    fsw = build_executive(plan_of(sc), design_for(sc)).fsw
    x = sc.x0.copy()
    x[[1, 3]] = np.nan                                   # γ and α: not measured
    assert fsw.frame_event(SensorFrame(0, x, True, 0.0)) == "none"
    x[2] = np.nan                                        # h: measured
    assert fsw.frame_event(SensorFrame(0, x, True, 0.0)) == "invalid_input"


def test_the_filter_certificate_applies_the_guards_test_to_the_filters_own_terms():
    """The certificate's term sizes at every row (all rows at once) are the norms of the terms
    the filter adds (one row at a time, its readable path); the series converges at the split's
    own state at every row, and the certificate says where over a box of states."""
    from fsw.analysis.certificate import envelope_of
    from fsw.analysis.filter_certificate import certify_filter, term_sizes
    from fsw.estimation.thetad_filter import frozen_hold

    split = Pendulum().A(np.zeros(2))
    settings = _settings(rows=60, q=0.05, n_terms=2, guard="off")
    flt = ThetaDFilter(Pendulum(), settings, split)
    phi, _ = frozen_hold(Pendulum(), np.array([1.2, 0.3]), H_STEP)
    sizes = term_sizes(flt.table, settings.H, settings.V, phi, 2)
    for row in (0, 7, 59):
        added = flt.covariance(row, phi) - flt.table.p0[row]
        assert sizes[row, 1] == pytest.approx(np.linalg.norm(added), rel=1e-10)
        assert sizes[row, 0] == pytest.approx(np.linalg.norm(flt.table.p0[row]), rel=1e-15)
    env = envelope_of(("theta", "omega"), np.zeros(2), {"theta": (-3.0, 3.0),
                                                          "omega": (-1.0, 1.0)}, 7)
    cert = certify_filter(Pendulum(), flt.table, settings.H, settings.V, 3, env, "hash")
    assert cert.rows == flt.table.rows and cert.certifies(0, np.zeros(2))
    assert 0.0 < cert.converged_fraction() <= 1.0
    assert cert.meta["kind"] == "thetad_filter"


@pytest.mark.parametrize("scenario, states", [("rlv", ("v", "h")), ("benchmark2d", ("x1",)),
                                              ("j2formation", ("ex", "ey", "ez"))])
def test_the_built_in_plants_declare_what_their_sensors_measure(scenario, states):
    """``navigation.measured = "declared"``: the plant's own realistic set (the RLV's air data
    and radar altimeter, the 2-D benchmark's position, the formation's relative position)."""
    sets = {"estimator": "thetad", "navigation": {"measured": "declared", "P0": 1.0, "W": 0.0,
                                                  "V": 1.0}}
    if scenario == "j2formation":
        sets["navigation"]["x0"] = [0.0] * 6
    plan = plan_of(load_scenario(scenario, sets))
    names = plan.plant.state_names
    assert tuple(names[i] for i in plan.navigation.measured) == states
    assert plan.navigation.H.shape == (len(states), len(names))


def test_declared_on_a_plant_that_declares_nothing_is_refused_naming_it():
    from pathlib import Path

    plant_file = Path(__file__).resolve().parents[1] / "scenarios" / "van_der_pol.py"
    with pytest.raises(ConfigError, match="declares no measured_states"):
        plan_of(load_scenario(str(plant_file), {"estimator": "ekf", "navigation": {
            "measured": "declared", "V": 1.0, "P0": 1.0, "W": 0.0}}))


@pytest.mark.slow
def test_a_delayed_sensor_is_compensated_and_the_log_still_verifies(tmp_path):
    """A sensor 2 cycles late (``sensor.delay_cycles``; the flight software knows it,
    ``navigation.delay_cycles``): the filter fuses each frame at its measurement's time and
    the law flies on the estimate carried forward to now. Its NEES against the current truth is
    the undelayed run's (to 10 %); not compensated (``navigation.delay_cycles = 0``) it is
    more than thirty times that (the first 20 s of the descent). The log re-executes bit for
    bit."""
    from config.scenario import parse_override
    from sim.app.main import main

    noise = {**dict([parse_override("sensor={noise_std=[1.0, 0.002, 2.0, 0.002], seed=3}")]),
             "t_max": 20.0}                    # the first 20 s of the descent: 1000 cycles
    late = {**noise, "sensor": {**noise["sensor"], "delay_cycles": 2}, "estimator": "thetad"}
    prompt = run_scenario_of(load_scenario("rlv", {**noise, "estimator": "thetad"}),
                             tmp_path / "p.npz")
    log = tmp_path / "late.mcap"
    from sim.engine.run import run_scenario

    compensated = run_scenario(load_scenario("rlv", late), tmp_path / "c.npz", log_path=log)
    ignored = run_scenario_of(load_scenario("rlv", {**late, "navigation": {"delay_cycles": 0}}),
                              tmp_path / "i.npz")
    ref = prompt.estimation["nees_mean"]
    assert abs(compensated.estimation["nees_mean"] - ref) < 0.1 * ref
    assert ignored.estimation["nees_mean"] > 30 * ref
    assert main(["verify", str(log)]) == 0
    with pytest.raises(ConfigError, match="delay_cycles.*prepares its state from the frame"):
        plan_of(load_scenario("j2formation", {"estimator": "ekf", "sensor": {
            "delay_cycles": 1}, "navigation": {"V": 1e-10}}))

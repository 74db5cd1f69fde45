"""Formation maneuver with J2: gravity, truth propagator, Xu–Wang model, factorization, tracking."""

import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fsw.interfaces import SensorFrame
from fsw.orbital import chief_rates, gravity, gravity_gradient, relative_acceleration
from fsw.plant import factorization_residual
from fsw.plants.j2_formation import J2Tracking
from sim.app.main import main
from sim.truth.orbit_frames import chief_parameters, elements_to_eci, relative_lvlh
from sim.truth.formation import FormationTruth

D = math.radians
Z = np.array([0.0, 0.0, 1.0])
T_CHIEF = 2 * math.pi * math.sqrt(6952.0**3 / 398600.4418)


def _initial():
    rc, vc = elements_to_eci(6952.0, 0.001, D(97.7), 0.0, 0.0, 0.0)
    rd, vd = elements_to_eci(6955.10, 0.0046, D(97.3847), D(0.2406), D(47.2196), D(312.4508))
    return rc, vc, rd, vd


def _eci(_t, y):
    return np.concatenate([y[3:6], gravity(y[:3], Z), y[9:12], gravity(y[6:9], Z)])


def test_gravity_gradient_is_the_jacobian():
    p, zax = np.array([6000.0, 2000.0, 3000.0]), np.array([0.0, 0.6, 0.8])
    h = 1e-3
    fd = np.column_stack([(gravity(p + h * e, zax) - gravity(p - h * e, zax)) / (2 * h)
                          for e in np.eye(3)])
    assert np.abs(gravity_gradient(p, zax) - fd).max() < 1e-8 * np.abs(fd).max()


def test_truth_propagator_against_a_tight_reference_over_one_orbit():
    rc, vc, rd, vd = _initial()
    truth = FormationTruth(rc, vc, rd, vd, T_CHIEF, substeps=1, q=np.zeros((6, 6)), r=np.eye(3),
                           reference=lambda t: np.zeros(6))
    steps = int(T_CHIEF)                                          # one orbit of 1 s RK4 steps
    for _ in range(steps):
        truth.propagate(np.zeros(3), 1_000_000_000)
    t_end = steps * 1.0
    ref = solve_ivp(_eci, (0.0, t_end), np.concatenate([rc, vc, rd, vd]), method="DOP853",
                    rtol=1e-12, atol=1e-9)
    err_m = np.abs(truth.state - ref.y[:, -1])[[0, 1, 2, 6, 7, 8]].max() * 1e3
    assert err_m < 1.0


def test_xu_wang_model_matches_the_eci_truth_open_loop():
    rc, vc, rd, vd = _initial()
    eci = solve_ivp(_eci, (0.0, T_CHIEF), np.concatenate([rc, vc, rd, vd]), method="DOP853",
                    rtol=1e-12, atol=1e-9, dense_output=True)
    rel0 = relative_lvlh(rc, vc, gravity(rc, Z), rd, vd)

    def xw(_t, s):
        return np.concatenate([chief_rates(s[:6]), s[9:12], relative_acceleration(s[:6], s[6:9], s[9:12])])

    model = solve_ivp(xw, (0.0, T_CHIEF), np.concatenate([chief_parameters(rc, vc), rel0]),
                      method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)
    worst = 0.0
    for t in np.linspace(0.0, T_CHIEF, 13):
        y = eci.sol(t)
        rel = relative_lvlh(y[:3], y[3:6], gravity(y[:3], Z), y[6:9], y[9:12])
        worst = max(worst, np.linalg.norm(rel[:3] - model.sol(t)[6:9]) * 1e3)
    assert worst < 1e-4                                # metres over one orbit (measured ~1e-6)


@pytest.mark.parametrize("rank_one", [0.0, 1.0])
def test_error_dynamics_factorization_is_exact(rank_one, rng):
    plant = J2Tracking(rank_one=rank_one)
    rc, vc, rd, vd = _initial()
    worst = 0.0
    for k in range(40):
        t = float(rng.uniform(0, T_CHIEF))
        meas = np.concatenate([rng.uniform(-60, 60, 3), rng.uniform(-0.05, 0.05, 3),
                               chief_parameters(rc * (1 + 0.01 * k / 40), vc)])
        e = plant.prepare(SensorFrame(int(t * 1e9), meas))
        for x in (e, np.zeros(6), e * 1e-6):
            worst = max(worst, factorization_residual(plant, x, rng.uniform(-1e-4, 1e-4, 3)))
    assert worst < 1e-12


def _track(capsys, tmp_path, *extra):
    code = main(["run", "j2formation", "--json", "--rate", "0.1", "--out-dir", str(tmp_path), *extra])
    assert code == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.slow
@pytest.mark.parametrize("horizon", ["0.6T", "0.8T", "T"])
def test_tracking_error_below_1_cm_for_both_laws(horizon, capsys, tmp_path):
    td = _track(capsys, tmp_path, "--set", f'horizon="{horizon}"')
    fs = _track(capsys, tmp_path, "--set", f'horizon="{horizon}"', "--controller", "fsdre")
    for s in (td, fs):
        assert s["tracking"]["position_error_m"] < 0.01
        assert s["tracking"]["velocity_error_mps"] > 1.0       # S_f weights position only
    assert abs(td["cost"] - fs["cost"]) < 1e-3 * fs["cost"]


def test_the_compiled_flight_model_is_the_readable_one_to_rounding():
    """A(e), f(e), the feed-forward and the tracking error from a measurement: both paths on
    the same frames (rank-one and mean-value Γ)."""
    import numpy as np

    from config.plan import plan_of
    from config.scenario import load_scenario
    from fsw.interfaces import SensorFrame
    from sim.engine.vehicles import make_truth

    rng = np.random.default_rng(11)
    for rank_one in (0.0, 1.0):
        plants = {k: load_scenario("j2formation", {"model_kernel": k,
                                                   "plant_params.rank_one": rank_one}).plant
                  for k in ("numba", "numpy")}
        assert {k: p.model_kernel for k, p in plants.items()} == {"numba": "numba",
                                                                  "numpy": "numpy"}
        truth = make_truth(plan_of(load_scenario("j2formation", {})))
        for cycle in range(20):
            truth.propagate(1e-6 * rng.standard_normal(3), 10_000_000_000)
            frame = SensorFrame((cycle + 1) * 10_000_000_000, truth.measurement()[0])
            out = {}
            for k, p in plants.items():
                x = p.prepare(frame)
                out[k] = (x, p.A(x), p.f(x), p.feedforward(), p.B(x))
            for a, b in zip(out["numba"], out["numpy"]):
                np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-24)


def test_the_one_call_flight_cycle_is_the_calls_made_one_by_one():
    """The compiled model's prepare (context, tracking error and feed-forward in one compiled
    call) gives the same bits as setting the context, subtracting the reference and asking
    for the feed-forward, and a context set afterwards (held_context) is not served a stale
    feed-forward."""
    from config.plan import plan_of
    from config.scenario import load_scenario
    from sim.engine.vehicles import make_truth

    plant = load_scenario("j2formation", {"model_kernel": "numba"}).plant
    truth = make_truth(plan_of(load_scenario("j2formation", {})))
    rng = np.random.default_rng(12)
    for cycle in range(10):
        truth.propagate(1e-6 * rng.standard_normal(3), 10_000_000_000)
        frame = SensorFrame((cycle + 1) * 10_000_000_000, truth.measurement()[0])
        e, u_ff = plant.prepare(frame), plant.feedforward()
        chief, ref = plant.chief.copy(), plant._ref.copy()
        plant._set_context(np.asarray(frame.x[6:12], dtype=float), frame.t_ns * 1e-9)
        assert np.array_equal(chief, plant.chief) and np.array_equal(ref, plant._ref)
        assert np.array_equal(e, np.asarray(frame.x[:6]) - plant._ref)
        assert np.array_equal(u_ff, plant.feedforward())            # the one-by-one call
    plant.prepare(frame)
    with plant.held_context(0.0, np.asarray(frame.x[6:12]) * 1.001):
        held = plant.feedforward()
    assert not np.array_equal(held, u_ff) and np.array_equal(plant.feedforward(), u_ff)

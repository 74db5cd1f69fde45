"""RLV approach and landing: truth, flight model against truth, touchdown with both laws."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fsw.plants.rlv import RlvDownrange, RlvDownrange4
from sim.engine.run import design_for, run_scenario
from config.scenario import load_scenario
from sim.truth.rlv import RlvTruth

X0 = np.array([300.0, math.radians(-30.0), 10000.0, 0.0, math.radians(10.0)])


def _time_domain(p):
    def rhs(_t, y):
        v, g, h, _x, a = y
        rho = p["rho0"] * math.exp(-h / p["H"])
        cl = p["CL0"] * a
        cd = p["CD0"] + p["K"] * cl * cl
        return [-0.5 * rho * v * v * p["S_over_m"] * cd - p["g"] * math.sin(g),
                0.5 * rho * v * p["S_over_m"] * cl - p["g"] * math.cos(g) / v,
                v * math.sin(g), v * math.cos(g), 0.0]
    return rhs


def test_truth_matches_a_tight_reference_open_loop():
    plant = RlvDownrange()
    truth = RlvTruth(plant, X0, 20000.0, substeps=20, q=np.zeros((5, 5)), r=np.eye(1))
    for _ in range(100):                                # 2 s at 50 Hz, α̇ = 0
        truth.propagate(np.zeros(1), 20_000_000)
    ref = solve_ivp(_time_domain(plant.p), (0.0, 2.0), [300.0, X0[1], 10000.0, 0.0, X0[4]],
                    method="DOP853", rtol=1e-12, atol=1e-10)
    assert np.allclose(truth.state, ref.y[:, -1], rtol=1e-9, atol=1e-8)


def test_downrange_flight_model_matches_the_time_domain_truth():
    """The flight model's f(x) in X (eqs. 3.9–3.13) and the truth in t describe the same flight."""
    plant = RlvDownrange()
    sol_t = solve_ivp(_time_domain(plant.p), (0.0, 3.0), [300.0, X0[1], 10000.0, 0.0, X0[4]],
                      method="DOP853", rtol=1e-12, atol=1e-10)
    x_end = sol_t.y[3, -1]
    sol_x = solve_ivp(lambda _x, s: plant.f(s), (0.0, x_end), X0, method="DOP853",
                      rtol=1e-12, atol=1e-10)
    v, g, h, t, a = sol_x.y[:, -1]
    assert np.allclose([v, g, h, a], sol_t.y[[0, 1, 2, 4], -1], rtol=1e-8)
    assert abs(t - 3.0) < 1e-8                               # t' = 1/(v cos γ) integrates to t


def test_touchdown_is_located_exactly_at_x_final():
    plant = RlvDownrange4()
    truth = RlvTruth(plant, X0[[0, 1, 2, 4]], 600.0, substeps=5, q=np.zeros((4, 4)), r=np.eye(1))
    while not truth.done:
        truth.propagate(np.zeros(1), 20_000_000)
    td = truth.outcome()["touchdown"]
    assert td["reached_x_final"] and td["downrange_ft"] == 600.0
    ref = solve_ivp(_time_domain(plant.p), (0.0, 5.0), [300.0, X0[1], 10000.0, 0.0, X0[4]],
                    method="DOP853", rtol=1e-12, atol=1e-10, dense_output=True,
                    events=lambda _t, y: y[3] - 600.0)
    t_hit = ref.t_events[0][0]
    assert abs(td["time_s"] - t_hit) < 1e-6
    assert abs(td["h_ft"] - ref.sol(t_hit)[2]) < 1e-4


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["thetad", "fsdre"])
def test_touchdown_meets_the_requirement_with_both_laws(controller, tmp_path):
    res = run_scenario(load_scenario("rlv", {"controller": controller}), tmp_path / "g.npz")
    td = res.outcome["touchdown"]
    assert td["ok"], td
    assert abs(td["h_ft"]) < 1.0 and abs(td["gamma_deg"]) < 1.0 and td["sink_rate_ftps"] < 9.0


@pytest.mark.slow
def test_five_state_model_singularity_is_flagged_and_the_landing_still_holds(tmp_path):
    scenario = load_scenario("rlv5", {})
    table = design_for(scenario)
    bad = np.flatnonzero(~table.usable)
    assert bad.size > 0 and bad.min() > 0.8 * table.cycles       # only near X_f
    assert table.lyap_cond[-1] > 1e15
    res = run_scenario(scenario, tmp_path / "g.npz")
    assert "unusable" in res.guard
    assert res.outcome["touchdown"]["ok"], res.outcome

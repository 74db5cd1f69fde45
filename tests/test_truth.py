"""The truth integrator: RK4 order and accuracy against known solutions."""

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.integrate import solve_ivp

from fsw.plants.benchmark2d import Benchmark2D
from sim.truth.integrators import rk4_step
from sim.truth.plant_truth import PlantTruth


def test_rk4_is_fourth_order_on_a_linear_system():
    a = np.array([[0.0, 1.0], [-4.0, -0.3]])
    y0 = np.array([1.0, 0.0])
    exact = sla.expm(a * 2.0) @ y0
    errors = []
    for steps in (50, 100, 200):
        y = y0.copy()
        for _ in range(steps):
            y = rk4_step(lambda v: a @ v, y, 2.0 / steps)
        errors.append(np.linalg.norm(y - exact))
    ratios = [e0 / e1 for e0, e1 in zip(errors, errors[1:])]
    assert all(14.0 < r < 18.0 for r in ratios), ratios      # 2⁴ = 16


def test_benchmark_truth_matches_a_tight_reference_with_held_command():
    plant = Benchmark2D()
    q, r = np.eye(2), 2 * np.eye(2)
    truth = PlantTruth(plant, np.array([1.0, -1.0]), substeps=4, q=q, r=r)
    u = np.array([-0.2, 0.3])
    dt_ns = 1_000_000
    for _ in range(500):
        truth.propagate(u, dt_ns)
    ref = solve_ivp(lambda _t, x: plant.f(x) + u, (0.0, 0.5), [1.0, -1.0], method="DOP853",
                    rtol=1e-13, atol=1e-14)
    assert np.linalg.norm(truth.x - ref.y[:, -1]) < 1e-11
    # the control cost of a constant command is exact
    assert np.isclose(truth.control_cost, 0.5 * u @ r @ u * 0.5, rtol=1e-12)


@pytest.mark.parametrize("scenario, overrides, cycles, rtol", [
    ("benchmark2d", {}, 400, 1e-14),
    ("consensus", {}, 200, 1e-13),
    ("j2formation", {"horizon": "", "tf": 600.0}, 60, 1e-12),
    ("rlv", {}, 300, 1e-12),
    ("rlv5", {}, 300, 1e-12),
])
def test_the_compiled_truth_is_the_readable_one_to_rounding(scenario, overrides, cycles, rtol):
    """Same inputs into both paths, cycle by cycle: states, costs and measurements agree to
    rounding (the compiled path is not another model)."""
    from config.plan import plan_of
    from config.scenario import load_scenario
    from sim.engine.vehicles import make_truth

    sc = load_scenario(scenario, overrides)
    fast, slow = (make_truth(plan_of(load_scenario(scenario, {**overrides, "truth_kernel": k})))
                  for k in ("numba", "numpy"))
    assert (fast.path, slow.path) == ("numba", "numpy")
    rng = np.random.default_rng(7)
    period = plan_of(sc).clock.period_ns
    scale = {"j2formation": 1e-6, "rlv": 0.01, "rlv5": 0.01}.get(scenario, 0.1)
    for _ in range(cycles):
        u = scale * rng.standard_normal(sc.plant.m)
        fast.propagate(u, period)
        slow.propagate(u, period)
    np.testing.assert_allclose(fast.state, slow.state, rtol=rtol, atol=0.0)
    np.testing.assert_allclose(fast.measurement()[0], slow.measurement()[0], rtol=1e-9, atol=1e-12)
    assert fast.state_cost == pytest.approx(slow.state_cost, rel=1e-9)
    assert fast.control_cost == pytest.approx(slow.control_cost, rel=1e-12)


def test_the_running_control_cost_integrand_is_the_readable_one() -> None:
    """½ uᵀRu: the compiled truths' ordered sum is the readable paths' BLAS products to the bit
    for the built-in plants' 1 to 3 controls (what keeps the compiled runs' costs unchanged);
    beyond, the compiled truths take the BLAS products, which the ordered sum meets to rounding."""
    from sim.truth import plant_native
    from sim.truth.integrators import half_quadratic

    rng = np.random.default_rng(12)
    for m in range(1, 7):
        r = rng.standard_normal((m, m))
        r = r @ r.T + np.eye(m)
        for _ in range(300):
            u = rng.standard_normal(m) * 10.0 ** rng.uniform(-6, 6)
            compiled, readable = plant_native.half_quadratic(u, r), half_quadratic(u, r)
            assert readable == 0.5 * float(u @ r @ u) and compiled == readable
            ordered = plant_native._half_quadratic_ordered(u, r)
            assert ordered == readable if m <= 3 else ordered == pytest.approx(readable,
                                                                               rel=1e-13)


def test_a_user_truth_cycle_runs_and_the_built_in_in_place_twins_are_the_cycles() -> None:
    """A plant class giving ``native_truth_cycle`` gets it (and no in-place twin); the built-in
    plants advance their state in place with the same bits as their returning cycles."""
    from sim.truth import plant_native

    class OwnCycle(Benchmark2D):
        native_truth_cycle = staticmethod(plant_native.benchmark2d_cycle)

    class NoCycle(Benchmark2D):
        pass

    plant = Benchmark2D()
    assert plant_native.cycle_for(plant) is plant_native.benchmark2d_cycle
    assert plant_native.cycle_into_for(plant) is plant_native.benchmark2d_cycle_into
    assert plant_native.cycle_for(OwnCycle()) is plant_native.benchmark2d_cycle
    assert plant_native.cycle_into_for(OwnCycle()) is None
    assert plant_native.cycle_for(NoCycle()) is None and plant_native.cycle_into_for(NoCycle()) is None

    q, r = np.eye(2), np.eye(2)
    truths = [PlantTruth(p, np.array([1.5, -0.7]), 4, q, r, kernel="numba")
              for p in (plant, OwnCycle())]
    readable = PlantTruth(NoCycle(), np.array([1.5, -0.7]), 4, q, r, kernel="numba")
    assert [t.path for t in (*truths, readable)] == ["numba", "numba", "numpy"]
    rng = np.random.default_rng(3)
    for _ in range(50):
        u = 0.2 * rng.standard_normal(2)
        for t in (*truths, readable):
            t.propagate(u, 1_000_000)
    in_place, own = truths
    assert in_place._y.tobytes() == own._y.tobytes()              # the same bits
    np.testing.assert_allclose(in_place.state, readable.state, rtol=1e-13)

    y = np.array([0.3, 0.2, 0.0, 0.0])
    before = y.copy()
    returned = plant_native.two_body_cycle(np.array([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]),
                                           np.zeros(3), np.eye(6), 0.0, 1e-3, 4)
    advanced = np.array([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    plant_native.two_body_cycle_into(advanced, np.zeros(3), np.eye(6), 0.0, 1e-3, 4)
    assert returned.tobytes() == advanced.tobytes()
    assert plant_native.benchmark2d_cycle(y, np.zeros(2), q, 0.0, 1e-3, 4) is not y
    assert y.tobytes() == before.tobytes()                         # the returning one copies


@pytest.mark.parametrize("scenario, module, name", [
    ("benchmark2d", "plant_native", "cycle_into_for"),
    ("rlv5", "rlv_native", "rlv_cycle"),
    ("j2formation", "formation_native", "formation_cycle"),
])
def test_a_compiled_truth_is_warmed_at_construction_without_moving(scenario, module, name,
                                                                   monkeypatch) -> None:
    """Building a compiled truth calls its compiled cycle once, on a scratch copy of its state
    (numba loads a function from its cache at the first call: that belongs to start-up, not to
    cycle 0); the truth's state, time and costs are those it was built with."""
    import importlib

    from config.plan import plan_of
    from config.scenario import load_scenario
    from sim.engine.vehicles import make_truth

    mod = importlib.import_module(f"sim.truth.{module}")
    real, calls = getattr(mod, name), []

    def recorder(kernel):
        def recording(*args):
            calls.append(args[0])
            return kernel(*args)
        return recording

    if name == "cycle_into_for":                     # the plant truth takes its cycle at build
        monkeypatch.setattr(mod, name, lambda plant: recorder(real(plant)))
    else:
        monkeypatch.setattr(mod, name, recorder(real))
    fresh = make_truth(plan_of(load_scenario(scenario, {})))
    readable = make_truth(plan_of(load_scenario(scenario, {"truth_kernel": "numpy"})))
    assert fresh.path == "numba" and len(calls) == 1
    assert calls[0] is not fresh._y and calls[0].shape == fresh._y.shape
    assert fresh.state.tobytes() == readable.state.tobytes()
    assert (fresh.t_ns, fresh.state_cost, fresh.control_cost) == (0, 0.0, 0.0)


def test_every_named_truth_model_resolves_and_an_unknown_name_is_refused():
    from fsw.errors import ConfigError
    from sim.truth import TRUTH_MODELS, truth_class

    for name in TRUTH_MODELS:
        model = truth_class(name)
        assert all(hasattr(model, member) for member in (
            "from_scenario", "measurement", "propagate", "outcome")), name
    with pytest.raises(ConfigError, match=r"key 'truth': 'orbit', expected one of \['formation', "
                                          r"'plant', 'rlv'\]"):
        truth_class("orbit")


@pytest.mark.parametrize("scenario", ["benchmark2d", "rlv", "j2formation"])
def test_state_and_costs_is_the_state_then_the_running_costs(scenario):
    """What the loop's track keeps a cycle: the truth's state, then its two running costs, as
    the separate properties give them (one new array, not a view of the truth's)."""
    from config.plan import plan_of
    from config.scenario import load_scenario
    from sim.engine.vehicles import make_truth

    truth = make_truth(plan_of(sc := load_scenario(scenario)))
    u = np.full(sc.plant.m, 1e-3)
    for _ in range(3):
        truth.propagate(u, 10_000_000)
    values = truth.state_and_costs
    assert values.tobytes() == np.concatenate(
        [truth.state, [truth.state_cost, truth.control_cost]]).tobytes()
    assert truth.control_cost > 0.0
    values[:] = np.nan                      # the caller's own copy
    assert np.all(np.isfinite(truth.state_and_costs))

"""The truth integrator: RK4 order and accuracy against known solutions."""

import numpy as np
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

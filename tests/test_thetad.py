"""The θ-D online step: the recursion, θ-invariance, the guard, the settings."""

import numpy as np
import pytest
import scipy.linalg as sla

from fsw.errors import ConfigError
from fsw.laws.thetad import ThetaDLaw, ThetaDSettings
from tests.conftest import LinearPlant, StateDependentB, design_for_plant


def test_series_converges_to_the_are_solution_of_the_full_linear_plant():
    """Far from tf, T0 is the ARE solution of (A0, g0) and the θ-D series is the perturbation
    series of the ARE of (A0 + ΔA, g0 + Δg): it exercises every term, G1 and G2 included."""
    plant = LinearPlant()
    table = design_for_plant(plant, n_terms=7)
    r = np.diag([1.0, 2.0])
    p_full = sla.solve_continuous_are(plant.A_full, plant.B_full, np.eye(3), r)
    x = np.array([1.0, -0.5, 0.25])
    u_exact = -np.linalg.solve(r, plant.B_full.T @ p_full @ x)
    errors = []
    for n_terms in range(1, 8):
        law = ThetaDLaw(plant, table, ThetaDSettings(n_terms=n_terms, guard="off"))
        errors.append(np.linalg.norm(law.step(0, x).u - u_exact))
    assert all(b < 0.5 * a for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] < 1e-7 * np.linalg.norm(u_exact)


def test_contributions_sum_to_the_command():
    plant = StateDependentB()
    table = design_for_plant(plant, n_terms=4)
    law = ThetaDLaw(plant, table, ThetaDSettings(n_terms=4, guard="off"))
    res = law.step(3, np.array([0.7, -0.2]))
    assert res.terms_used == 4
    total = res.contributions[0].copy()
    for row in res.contributions[1:4]:
        total += row
    assert np.array_equal(total, res.u)
    assert np.all(res.term_norms[1:] > 0)


@pytest.mark.parametrize("plant_cls", [LinearPlant, StateDependentB])
def test_command_does_not_depend_on_theta(plant_cls):
    plant = plant_cls()
    table = design_for_plant(plant, n_terms=4)
    x = np.asarray(plant.defaults["x0"], dtype=float) * 1.3
    base = ThetaDLaw(plant, table, ThetaDSettings(n_terms=4, theta=1.0, guard="off")).step(2, x)
    for theta in (0.5, 0.1, 3.0, -2.0):
        other = ThetaDLaw(plant, table, ThetaDSettings(n_terms=4, theta=theta, guard="off"))
        res = other.step(2, x)
        assert np.allclose(res.u, base.u, rtol=1e-12, atol=1e-14 * np.abs(base.u).max())
        assert np.allclose(res.contributions, base.contributions, rtol=1e-11,
                           atol=1e-13 * np.abs(base.u).max())


def _divergent_setup():
    from fsw.plants.benchmark2d import Benchmark2D
    plant = Benchmark2D()
    table = design_for_plant(plant, n_terms=3)
    return plant, table, np.array([10.0, 10.0])   # ‖T1‖ ≫ ‖T0‖ here


def test_truncate_guard_drops_growing_terms_on_this_cycle_only():
    plant, table, x_big = _divergent_setup()
    law = ThetaDLaw(plant, table, ThetaDSettings(n_terms=3, guard="truncate"))
    res = law.step(0, x_big)
    assert res.guard == "truncated" and res.terms_used == 1
    assert res.term_norms[1] > res.term_norms[0]
    t0_only = -(table.r_inv @ table.T0[0] @ x_big)
    assert np.allclose(res.u, t0_only, rtol=1e-14)
    small = law.step(1, np.array([1.0, -1.0]))
    assert small.guard == "none" and small.terms_used == 3


def test_hold_guard_latches_for_the_rest_of_the_run():
    plant, table, x_big = _divergent_setup()
    law = ThetaDLaw(plant, table, ThetaDSettings(n_terms=3, guard="hold"))
    assert law.step(0, x_big).guard == "held"
    later = law.step(100, np.array([1.0, -1.0]))
    assert later.guard == "held"
    assert np.allclose(later.u, -(table.r_inv @ table.T0[0] @ np.array([1.0, -1.0])))
    law.reset()
    assert law.step(100, np.array([1.0, -1.0])).guard == "none"


def test_guard_off_keeps_every_term():
    plant, table, x_big = _divergent_setup()
    res = ThetaDLaw(plant, table, ThetaDSettings(n_terms=3, guard="off")).step(0, x_big)
    assert res.guard == "none" and res.terms_used == 3


def test_anytime_budget_limits_the_terms():
    plant = StateDependentB()
    table = design_for_plant(plant, n_terms=4)
    law = ThetaDLaw(plant, table, ThetaDSettings(n_terms=4, guard="off"))
    full = law.step(5, np.array([0.5, 0.1]))
    part = law.step(5, np.array([0.5, 0.1]), max_terms=2)
    assert part.terms_used == 2
    assert np.array_equal(part.contributions[:2], full.contributions[:2])
    assert not np.any(part.contributions[2:])


@pytest.mark.parametrize("settings, key", [
    (ThetaDSettings(n_terms=0), "n_terms"),
    (ThetaDSettings(n_terms=9), "n_terms"),
    (ThetaDSettings(theta=0.0), "theta"),
    (ThetaDSettings(guard="sometimes"), "guard"),
])
def test_bad_settings_are_named(settings, key):
    plant = StateDependentB()
    table = design_for_plant(plant, n_terms=3)
    with pytest.raises(ConfigError, match=key):
        ThetaDLaw(plant, table, settings)


def test_the_compiled_step_refuses_a_state_not_of_the_plants_shape():
    """The compiled kernels read vectors by the plant's sizes (no bounds checks): a state or
    feedback of another shape is refused with its shape named, before any compiled call."""
    plant = LinearPlant()
    law = ThetaDLaw(plant, design_for_plant(plant, n_terms=3), ThetaDSettings(sdc_kernel="numpy"))
    x = np.array([1.0, 0.5, -0.5])
    assert np.all(np.isfinite(law.step(0, x).u))
    with pytest.raises(ValueError, match=r"state of shape \(2,\)"):
        law.step(0, x[:2])
    with pytest.raises(ValueError, match=r"feedback of shape \(4,\)"):
        law.step(0, x, feedback=np.ones(4))

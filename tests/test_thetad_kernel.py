"""The compiled kernel against the numpy reference path of the θ-D step."""

import numpy as np
import pytest

from fsw.laws.thetad import ThetaDLaw, ThetaDSettings
from fsw.plants.benchmark2d import Benchmark2D
from tests.conftest import LinearPlant, StateDependentB, design_for_plant


@pytest.mark.parametrize("plant_cls", [Benchmark2D, LinearPlant, StateDependentB])
@pytest.mark.parametrize("guard, measure", [("off", "matrix"), ("truncate", "matrix"),
                                            ("truncate", "control")])
def test_kernel_matches_reference(plant_cls, guard, measure, rng):
    plant = plant_cls()
    if plant_cls is Benchmark2D:
        plant.defaults = dict(plant.defaults, tf=1.0)
    table = design_for_plant(plant, n_terms=5)
    fast = ThetaDLaw(plant, table, ThetaDSettings(n_terms=5, guard=guard, kernel="numba",
                                                  guard_measure=measure))
    ref = ThetaDLaw(plant, table, ThetaDSettings(n_terms=5, guard=guard, kernel="numpy",
                                                 guard_measure=measure))
    for _ in range(50):
        k = int(rng.integers(0, table.cycles))
        x = rng.uniform(-1.5, 1.5, plant.n)
        a, b = fast.step(k, x), ref.step(k, x)
        assert a.terms_used == b.terms_used and a.guard == b.guard
        scale = max(1.0, float(np.max(np.abs(b.contributions))))
        assert np.max(np.abs(a.contributions - b.contributions)) <= 1e-12 * scale
        assert np.max(np.abs(a.term_norms - b.term_norms)) <= 1e-12 * max(1.0, b.term_norms.max())


def test_kernel_is_deterministic():
    plant = StateDependentB()
    table = design_for_plant(plant, n_terms=4)
    x = np.array([0.3, -0.7])
    runs = [ThetaDLaw(plant, table, ThetaDSettings(n_terms=4)).step(9, x) for _ in range(3)]
    assert all(np.array_equal(r.contributions, runs[0].contributions) for r in runs)

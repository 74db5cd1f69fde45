"""The factorization check A(x) x + B(x) u = f(x) + B(x) u, for every plant."""

import numpy as np
import pytest

from fsw.plant import factorization_residual
from fsw.plants.benchmark2d import Benchmark2D
from fsw.plants.two_body import TwoBody
from sim.scenario import resolve_plant_class
from tests.conftest import LinearPlant, StateDependentB

PLANTS = {
    "benchmark2d": Benchmark2D,
    "two_body": TwoBody,
    "van_der_pol": resolve_plant_class("scenarios/van_der_pol.py"),
    "linear_test": LinearPlant,
    "sdb_test": StateDependentB,
}

# states where a coefficient is a removable singularity, per plant
SINGULAR_POINTS = {"sdb_test": [np.array([0.0, 0.3]), np.array([0.0, 0.0])]}


@pytest.mark.parametrize("name", sorted(PLANTS))
def test_factorization_is_exact(name, rng):
    plant = PLANTS[name]()
    states = [rng.uniform(-3, 3, plant.n) for _ in range(200)]
    if name == "two_body":                      # |r| > 0: keep away from the centre
        states = [np.concatenate([s[:3] / np.linalg.norm(s[:3]) * 1.2, s[3:]]) for s in states]
    if name != "two_body":
        states += [np.zeros(plant.n)]
    states += SINGULAR_POINTS.get(name, [])
    worst = 0.0
    for x in states:
        u = rng.uniform(-2, 2, plant.m)
        worst = max(worst, factorization_residual(plant, x, u))
    assert worst < 1e-12


@pytest.mark.parametrize("name", sorted(PLANTS))
def test_declared_split_is_consistent(name):
    plant = PLANTS[name]()
    for method, shape in (("A0", (plant.n, plant.n)), ("g0", (plant.n, plant.m))):
        value = getattr(plant, method)()
        if value is not None:
            assert np.asarray(value).shape == shape


def test_a_wrong_factorization_is_caught():
    class Wrong(Benchmark2D):
        def A(self, x):
            return np.array([[1.0, 1.0], [1.0, -1.0]])   # drops the cubic terms

    assert factorization_residual(Wrong(), np.array([1.0, 2.0]), np.zeros(2)) > 0.1

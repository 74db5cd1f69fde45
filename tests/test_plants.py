"""The factorization check A(x) x + B(x) u = f(x) + B(x) u, for every plant."""

import numpy as np
import pytest

from fsw.plant import factorization_residual
from fsw.plants.benchmark2d import Benchmark2D
from fsw.plants.rlv import RlvDownrange, RlvDownrange4
from fsw.plants.two_body import TwoBody
from config.scenario import resolve_plant_class
from tests.conftest import LinearPlant, StateDependentB

PLANTS = {
    "benchmark2d": Benchmark2D,
    "two_body": TwoBody,
    "rlv": RlvDownrange,
    "rlv4": RlvDownrange4,
    "van_der_pol": resolve_plant_class("scenarios/van_der_pol.py"),
    "linear_test": LinearPlant,
    "sdb_test": StateDependentB,
}

# states where a coefficient is a removable singularity, per plant
SINGULAR_POINTS = {
    "sdb_test": [np.array([0.0, 0.3]), np.array([0.0, 0.0])],
    # tan γ / γ at γ = 0 and (1 − e^{−h/H}) / h at h = 0, separately and together
    "rlv": [np.array([300.0, 0.0, 5000.0, 10.0, 0.1]), np.array([300.0, -0.3, 0.0, 10.0, 0.1]),
            np.array([250.0, 0.0, 0.0, 60.0, 0.2]), np.array([250.0, 1e-9, 1e-9, 60.0, 0.2])],
    "rlv4": [np.array([300.0, 0.0, 5000.0, 0.1]), np.array([300.0, -0.3, 0.0, 0.1]),
             np.array([250.0, 0.0, 0.0, 0.2]), np.array([250.0, 1e-9, 1e-9, 0.2])],
}


def _envelope_states(name, plant, rng):
    """200 states inside each plant's envelope."""
    if name.startswith("rlv"):
        lo = np.array([100.0, -1.3, 0.0, 0.0, -0.3])
        hi = np.array([450.0, 1.3, 15000.0, 120.0, 0.7])
        keep = [0, 1, 2, 3, 4] if plant.n == 5 else [0, 1, 2, 4]
        return [rng.uniform(lo, hi)[keep] for _ in range(200)]
    states = [rng.uniform(-3, 3, plant.n) for _ in range(200)]
    if name == "two_body":                      # |r| > 0: keep away from the centre
        return [np.concatenate([s[:3] / np.linalg.norm(s[:3]) * 1.2, s[3:]]) for s in states]
    return states + [np.zeros(plant.n)]


@pytest.mark.parametrize("name", sorted(PLANTS))
def test_factorization_is_exact(name, rng):
    plant = PLANTS[name]()
    states = _envelope_states(name, plant, rng) + SINGULAR_POINTS.get(name, [])
    worst = 0.0
    for x in states:
        u = rng.uniform(-2, 2, plant.m)
        worst = max(worst, factorization_residual(plant, x, u))
    assert worst < 1e-12


@pytest.mark.parametrize("name", sorted(PLANTS))
def test_declared_split_is_consistent(name):
    from fsw.plant import declared_split

    plant = PLANTS[name]()
    for value, shape in zip(declared_split(plant), ((plant.n, plant.n), (plant.n, plant.m))):
        if value is not None:
            assert np.asarray(value).shape == shape


def test_a_wrong_factorization_is_caught():
    class Wrong(Benchmark2D):
        def A(self, x):
            return np.array([[1.0, 1.0], [1.0, -1.0]])   # drops the cubic terms

    assert factorization_residual(Wrong(), np.array([1.0, 2.0]), np.zeros(2)) > 0.1


@pytest.mark.parametrize("cls_name", ["RlvDownrange", "RlvDownrange4"])
def test_rlv_batched_model_equals_the_one_state_model(cls_name):
    """f_batch, A_batch, B_batch (what the D-term prediction and the certificate use) agree
    with f, A, B on the envelope, at γ = 0 and at h = 0."""
    from fsw.plants import rlv

    plant = getattr(rlv, cls_name)()
    rng = np.random.default_rng(7)
    cols = [rng.uniform(200, 350, 40), rng.uniform(-0.6, 0.05, 40), rng.uniform(0, 1e4, 40)]
    cols += [rng.uniform(0, 60, 40)] if plant.n == 5 else []
    xs = np.stack(cols + [rng.uniform(0, 0.5, 40)], axis=1)
    xs[0, 1], xs[1, 2] = 0.0, 0.0
    for name in ("f", "A", "B"):
        one = np.stack([getattr(plant, name)(x) for x in xs])
        assert np.allclose(getattr(plant, f"{name}_batch")(xs), one, rtol=1e-13, atol=1e-300)


def test_the_plant_core_and_its_opt_in_protocols():
    """The core is what every plant writes; each optional part is a protocol a plant declares by
    inheriting it, and a hook defined without its protocol is refused by name (it would never be
    called)."""
    from fsw.errors import ConfigError
    from fsw.plant import (PROTOCOLS, BatchedModel, CompiledModel, DeclaredSplit, FrameModel,
                           Plant, ReferenceModel, validate_plant_class)
    from fsw.plants.j2_formation import J2Tracking

    core = {n for n in vars(Plant) if not n.startswith("_") and callable(vars(Plant)[n])}
    assert core == {"select_model_kernel", "f", "A", "B", "measured_names", "model_state"}
    hooks = [h for names in PROTOCOLS.values() for h in names]
    assert len(hooks) == len(set(hooks)) and not set(hooks) & set(vars(Plant))
    assert all(issubclass(J2Tracking, p) for p in (FrameModel, ReferenceModel, CompiledModel))
    assert not issubclass(J2Tracking, (DeclaredSplit, BatchedModel))

    class Forgot(Plant):                                    # the core alone, no protocol
        name = "forgot"
        state_names, state_units = ("x",), ("1",)
        control_names, control_units = ("u",), ("1",)

        def f(self, x):
            return -x

        def A(self, x):
            return -np.eye(1)

        def B(self, x):
            return np.eye(1)

        def A0(self):
            return -np.eye(1)

        def prepare(self, frame):
            return frame.x

    with pytest.raises(ConfigError, match=r"defines A0, prepare but does not declare "
                                          r"DeclaredSplit, FrameModel"):
        validate_plant_class(Forgot())

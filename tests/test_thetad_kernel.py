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


@pytest.mark.parametrize("scenario, extra", [("benchmark2d", []), ("rlv", []),
                                             ("benchmark2d", ["--set", "discrete=true"])])
def test_a_whole_run_is_the_same_to_the_bit_with_the_sdc_compiled_or_called(capsys, tmp_path,
                                                                              scenario, extra):
    """paths.sdc says where A(x), B(x) were evaluated; the run's cost and final state do not
    depend on it (model_kernel = "numpy" calls the plant's numpy methods instead)."""
    import json

    from sim.app.main import main

    def run(*more):
        assert main(["run", scenario, "--no-log", "--out-dir", str(tmp_path), "--json",
                     "--set", "tf=0.5" if scenario == "benchmark2d" else "tf=2000.0",
                     *extra, *more]) == 0
        return json.loads(capsys.readouterr().out)

    compiled, called = run(), run("--set", 'model_kernel="numpy"')
    assert compiled["paths"]["sdc"] == "compiled" and called["paths"]["sdc"] == "python"
    assert compiled["cost"] == called["cost"]
    assert compiled["final_state"] == called["final_state"]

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
    depend on it (sdc_kernel = "numpy", what older logs replay with, calls the plant's methods
    instead; so does model_kernel = "numpy")."""
    import json

    from sim.app.main import main

    def run(*more):
        assert main(["run", scenario, "--no-log", "--out-dir", str(tmp_path), "--json",
                     "--set", "tf=0.5" if scenario == "benchmark2d" else "tf=2000.0",
                     *extra, *more]) == 0
        return json.loads(capsys.readouterr().out)

    compiled = run()
    assert compiled["paths"]["sdc"] == "numba"
    for override in ('sdc_kernel="numpy"', 'model_kernel="numpy"'):
        called = run("--set", override)
        assert called["paths"]["sdc"] == "numpy"
        assert compiled["cost"] == called["cost"]
        assert compiled["final_state"] == called["final_state"]


def test_logs_from_before_the_compiled_sdc_replay_with_the_python_calls(capsys, tmp_path):
    """A log without the sdc_kernel key was made with the plant's A and B called from Python
    (the two-body's numpy |r| differs from the compiled one by ulps): it replays that way, and
    logs of either path verify bit for bit."""
    import json

    from replay.migrations import migrated
    from sim.app.main import main

    assert migrated({"model_kernel": "numba"}, 1)["sdc_kernel"] == "numpy"
    for sdc in ("numba", "numpy"):
        out = tmp_path / sdc
        assert main(["run", "consensus", "--json", "--out-dir", str(out), "--set", "tf=0.3",
                     "--set", f'sdc_kernel="{sdc}"']) == 0
        summary = json.loads(capsys.readouterr().out)
        assert summary["paths"]["sdc"] == sdc
        assert main(["verify", summary["log"]["path"], "--json"]) == 0
        assert json.loads(capsys.readouterr().out)["ok"]


def test_compiled_sdc_entries_are_refused_when_they_do_not_fit():
    """A subclass that overrides A or B gets no compiled entries (they would be the parent's
    model); entries sized for another plant are refused by name; call_sdc refuses arrays it
    cannot pass as raw float64 pointers."""
    from numba import njit
    from numba.core.errors import TypingError

    from fsw.errors import ConfigError
    from fsw.laws.thetad import native_sdc_of
    from fsw.native.sdc import NativeSdc, call_sdc

    class Tweaked(Benchmark2D):
        def A(self, x):
            return 2.0 * super().A(x)

    plant, tweaked = Benchmark2D(), Tweaked()
    for p in (plant, tweaked):
        p.select_model_kernel("numba")
    assert plant.native_sdc() is not None and tweaked.native_sdc() is None
    wrong = plant.native_sdc()._replace(n=3)
    with pytest.raises(ConfigError, match="n = 3"):
        wrong.check(plant)
    from fsw.plants import j2_native                    # a cfunc of the prepare's signature
    with pytest.raises(ConfigError, match="compiled B's signature"):
        plant.native_sdc()._replace(b=j2_native.prepare_native).check(plant)
    assert native_sdc_of(plant, ThetaDSettings(sdc_kernel="numpy")) is None

    @njit
    def evaluate(address, x, ctx, out):
        call_sdc(address, x, ctx, out)

    sdc = plant.native_sdc()
    with pytest.raises(TypingError, match="C-contiguous float64"):
        evaluate(sdc.addresses[0], np.arange(4.0)[::2], sdc.ctx, np.empty((2, 2)))
    assert isinstance(sdc, NativeSdc)


def test_a_checked_context_is_a_flat_view_of_the_plants_own():
    """The checked entries' context is the plant's context array viewed flat (one numba type
    for every plant's): the same memory, so what the plant writes into its own (the J2
    chief's frames, at every prepared frame) is what the compiled step reads."""
    from config.scenario import load_scenario

    plant = load_scenario("j2formation", {}).plant
    given = plant.native_sdc()
    checked = given.check(plant)
    assert given.ctx.ndim == 3 and checked.ctx.ndim == 1
    assert checked.ctx.size == given.ctx.size and np.shares_memory(checked.ctx, given.ctx)
    before = checked.ctx.copy()
    given.ctx[...] += 1.0
    assert np.array_equal(checked.ctx, before + 1.0)


def test_the_one_call_step_takes_its_entry_point_for_integers_with_the_same_bits(rng):
    """From its first call on, the law's one-call compiled step (the plant's compiled A and B)
    calls the compiled version's entry point (no dispatcher search, fsw/native/entry.py) for
    rows and positions given as Python or numpy integers, with the dispatcher's bits; any
    other number goes through the dispatcher."""
    from fsw.laws import thetad_kernel

    plant = Benchmark2D()
    plant.defaults = dict(plant.defaults, tf=1.0)
    plant.select_model_kernel("numba")
    table = design_for_plant(plant, n_terms=4)
    settings = ThetaDSettings(n_terms=4, guard="truncate", kernel="numba")
    fast, slow = ThetaDLaw(plant, table, settings), ThetaDLaw(plant, table, settings)
    assert fast._series == fast._series_native
    fast.step(0, np.array([0.5, -0.5]))
    entry = fast._native_entry
    assert entry is not None and entry is not thetad_kernel.thetad_step_native
    calls = []
    fast._native_entry = lambda *a: calls.append(type(a[3])) or entry(*a)
    slow._native_entry = thetad_kernel.thetad_step_native          # the dispatcher, always
    dt = table.dt_ns
    for i in range(40):
        k = int(rng.integers(0, table.cycles))
        x = rng.uniform(-1.5, 1.5, plant.n)
        s_ns = k * dt + int(rng.integers(-dt // 2, dt // 2)) if 0 < k < table.cycles - 1 else None
        key = np.int64(k) if i % 2 else k
        a, b = fast.step(key, x, s_ns=s_ns), slow.step(k, x, s_ns=s_ns)
        assert (a.terms_used, a.guard) == (b.terms_used, b.guard)
        for got, want in ((a.u, b.u), (a.contributions, b.contributions),
                          (a.term_norms, b.term_norms)):
            assert got.tobytes() == want.tobytes()
    assert calls == [int, np.int64] * 20
    routed = []                              # a float term count: to the dispatcher (a spy)
    fast._kernel = lambda *a: routed.append(type(a[-9])) or (1, 0)
    fast.step(3, np.array([0.5, -0.5]), max_terms=2.0)
    assert routed == [float] and len(calls) == 40

"""The discrete-time law (docs/method.md, "Discrete-time θ-D"): sampling, the discrete Riccati
solutions, the reduction to discrete LQ, the series, and runs."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.integrate import solve_ivp

from fsw.gains.discrete_riccati import backward_recursion, frozen_discrete_riccati
from fsw.gains.sampling import sample
from fsw.laws.fsdre_discrete import DiscreteFsdreLaw
from fsw.laws.thetad import ThetaDSettings
from fsw.laws.thetad_discrete import DiscreteThetaDLaw, series_inv, series_mul
from tests.conftest import LinearPlant, design_for_plant


def test_sampling_is_the_held_input_integral_of_plant_and_cost(rng):
    n, m, h = 3, 2, 0.37
    a, b = rng.normal(size=(n, n)), rng.normal(size=(n, m))
    q, r = np.diag([1.0, 2.0, 0.5]), np.diag([0.3, 2.0])
    phi, gamma, q_d, m_d, r_d = sample(a, b, q, r, h)
    for _ in range(3):
        x0, u = rng.normal(size=n), rng.normal(size=m)
        sol = solve_ivp(lambda t, y: np.concatenate([a @ y[:n] + b @ u,
                                                     [y[:n] @ q @ y[:n] + u @ r @ u]]),
                        (0.0, h), np.concatenate([x0, [0.0]]), rtol=1e-12, atol=1e-14)
        assert np.allclose(sol.y[:n, -1], phi @ x0 + gamma @ u, rtol=0, atol=1e-12)
        cost = x0 @ q_d @ x0 + 2 * x0 @ m_d @ u + u @ r_d @ u
        assert abs(sol.y[n, -1] - cost) <= 1e-11 * abs(cost)


@pytest.mark.parametrize("terminal", ["diagonal", "zero", "rank_one"])
def test_the_frozen_closed_form_is_the_recursion(rng, terminal):
    n, m, steps = 4, 2, 60
    a, b = rng.normal(size=(n, n)), rng.normal(size=(n, m))
    q, r = np.diag(rng.uniform(0.1, 2.0, n)), np.diag(rng.uniform(0.5, 2.0, m))
    s_f = {"diagonal": np.diag(rng.uniform(0.0, 5.0, n)), "zero": np.zeros((n, n)),
           "rank_one": np.outer(np.ones(n), np.ones(n))}[terminal]
    mats = sample(a, b, q, r, 0.1)
    rows = backward_recursion(*mats, s_f, steps)
    for j in (1, 5, 60):
        closed = frozen_discrete_riccati(*mats, s_f, j)
        assert np.allclose(closed, rows[steps - j], rtol=1e-10,
                           atol=1e-12 * np.abs(rows[steps - j]).max())


def _batch_lq(phi, gamma, q_d, m_d, r_d, s_f, x0, steps):
    """The optimal held commands u_0 … u_{N−1} of the sampled problem, by one least-squares
    solve over the whole horizon (no Riccati recursion): x = Sx x0 + Su U."""
    n, m = gamma.shape
    sx = np.zeros(((steps + 1) * n, n))
    su = np.zeros(((steps + 1) * n, steps * m))
    sx[:n] = np.eye(n)
    for k in range(steps):
        sx[(k + 1) * n:(k + 2) * n] = phi @ sx[k * n:(k + 1) * n]
        su[(k + 1) * n:(k + 2) * n] = phi @ su[k * n:(k + 1) * n]
        su[(k + 1) * n:(k + 2) * n, k * m:(k + 1) * m] += gamma
    big_q = sla.block_diag(*([q_d] * steps), s_f)
    big_m = np.zeros(((steps + 1) * n, steps * m))
    for k in range(steps):
        big_m[k * n:(k + 1) * n, k * m:(k + 1) * m] = m_d
    big_r = sla.block_diag(*([r_d] * steps))
    hess = su.T @ big_q @ su + big_r + su.T @ big_m + big_m.T @ su
    grad = (su.T @ big_q + big_m.T) @ sx @ x0
    return -np.linalg.solve(hess, grad).reshape(steps, m)


def test_constant_a_and_b_give_exactly_discrete_lq_on_the_sampled_plant_and_cost():
    """No split (A0 = A, g0 = B): every series term vanishes and the law's commands along the
    trajectory are the horizon-wide optimum computed independently (one least-squares solve)."""
    plant = LinearPlant()
    plant.A0 = lambda: plant.A_full                      # the exact split: ΔA = Δg = 0
    plant.g0 = lambda: plant.B_full
    d = {**plant.defaults, "tf": 2.0, "dt": 0.1}
    plant.defaults = d
    table = design_for_plant(plant, n_terms=3, form="discrete")
    law = DiscreteThetaDLaw(plant, table, ThetaDSettings(n_terms=3, guard="off", kernel="numpy"))
    compiled = DiscreteThetaDLaw(plant, table, ThetaDSettings(n_terms=3, guard="off"))
    tab = table.arrays
    mats = tuple(tab[name][0] for name in ("phi0", "gamma0", "q_d", "m_d", "r_d"))
    assert all(np.array_equal(tab["phi0"][k], mats[0]) for k in range(table.cycles))
    x0 = np.asarray(d["x0"])
    optimum = _batch_lq(*mats, tab["s_f"], x0, table.cycles)
    x = x0.copy()
    for k in range(table.cycles):
        res = law.step(k, x)
        assert np.all(res.term_norms[1:] == 0.0)
        assert np.allclose(res.u, optimum[k], rtol=1e-10, atol=1e-12)
        # the compiled exponential differs from scipy's in the last bits: terms of ~1e-15
        assert np.allclose(compiled.step(k, x).u, optimum[k], rtol=1e-10, atol=1e-12)
        x = mats[0] @ x + mats[1] @ res.u
    fsdre = DiscreteFsdreLaw(plant, table)
    assert np.allclose(fsdre.step(3, x0).u, law.step(3, x0).u, rtol=1e-9)


def test_the_series_is_the_perturbation_series_of_the_full_sampled_riccati_equation():
    """Far from tf, P0 is the DARE solution of the sampled split and the discrete series that of
    the sampled full plant (same sampled cost): the error to its command shrinks with every
    added term."""
    plant = LinearPlant()
    table = design_for_plant(plant, n_terms=6, form="discrete")
    tab = table.arrays
    h = float(table.meta["sample_step"])
    phi, gamma = sample(plant.A_full, plant.B_full, np.eye(3), np.eye(2), h)[:2]
    q_d, m_d, r_d = tab["q_d"][0], tab["m_d"][0], tab["r_d"][0]
    r_inv_mt = np.linalg.solve(r_d, m_d.T)
    p_full = sla.solve_discrete_are(phi - gamma @ r_inv_mt, gamma, q_d - m_d @ r_inv_mt, r_d)
    x = np.array([1.0, -0.5, 0.25])
    pg = p_full @ gamma
    u_exact = -np.linalg.solve(r_d + gamma.T @ pg, (pg.T @ phi + m_d.T) @ x)
    errors = []
    for n_terms in range(1, 7):
        law = DiscreteThetaDLaw(plant, table, ThetaDSettings(n_terms=n_terms, guard="off"))
        errors.append(np.linalg.norm(law.step(0, x).u - u_exact))
    assert all(b < 0.5 * a for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] < 1e-7 * np.linalg.norm(u_exact)


def test_power_series_arithmetic(rng):
    a = [rng.normal(size=(3, 3)) for _ in range(3)]
    s = [np.eye(3) * 2 + rng.normal(size=(3, 3)) * 0.1, rng.normal(size=(3, 3))]
    inv = series_inv(s, 4)
    prod = series_mul(s, inv, 4)
    assert np.allclose(prod[0], np.eye(3)) and all(np.allclose(p, 0.0, atol=1e-12)
                                                  for p in prod[1:])
    theta = 0.01                                         # the series sums to the value
    value = sum(c * theta ** i for i, c in enumerate(series_mul(a, a, 4)))
    full = sum(c * theta ** i for i, c in enumerate(a))
    assert np.allclose(value, full @ full, rtol=1e-9)


def test_the_table_records_its_form_and_its_hash_covers_the_sampled_split(tmp_path):
    from fsw.gains import table as gain_table

    plant = LinearPlant()
    table = design_for_plant(plant, n_terms=3, form="discrete")
    assert table.form == "discrete" and table.meta["sample_step"] == 0.05
    path = gain_table.save(table, tmp_path / "d.npz")
    back = gain_table.load(path)
    assert back.content_hash == table.content_hash and back.form == "discrete"
    assert np.array_equal(back.arrays["phi0"], table.arrays["phi0"])
    continuous = design_for_plant(plant, n_terms=3)
    assert continuous.form == "continuous" and "form" not in continuous.meta


def _run(capsys, *args):
    from sim.app.main import main

    assert main(["run", *args, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_the_2d_benchmark_at_1khz_costs_what_the_continuous_law_costs(capsys, tmp_path):
    out = ["--no-log", "--out-dir", str(tmp_path), "--set", "tf=2.0"]
    for law in ("thetad", "fsdre"):
        cont = _run(capsys, "benchmark2d", "--controller", law, *out)["cost"]
        disc = _run(capsys, "benchmark2d", "--controller", law, "--set", "discrete=true", *out)
        assert abs(disc["cost"] - cont) <= 0.005 * cont, (law, disc["cost"], cont)
        assert disc["paths"]["law"] == "numba"


def test_at_20_hz_the_discrete_theta_d_beats_the_held_continuous_law(capsys, tmp_path):
    """The issue's 20 Hz figures: the discrete θ-D within 2 % of the discrete FSDRE and below the
    continuous law held over 50 ms; frozen at the sample's start it was 0.22 % above."""
    out = ["--no-log", "--out-dir", str(tmp_path), "--set", "dt=0.05"]
    cost = {(law, form): _run(capsys, "benchmark2d", "--controller", law, *out, "--set",
                              f"discrete={form}")["cost"]
            for law in ("thetad", "fsdre") for form in ("true", "false")}
    start = _run(capsys, "benchmark2d", *out, "--set", "discrete=true",
                 "--set", 'discrete_freeze="start"')["cost"]
    assert abs(cost["thetad", "true"] - cost["fsdre", "true"]) <= 0.02 * cost["fsdre", "true"]
    assert cost["thetad", "true"] < cost["thetad", "false"] < start, (cost, start)


def test_freezing_at_the_predicted_midpoint_makes_the_sampled_model_second_order():
    """One sample of the 2-D benchmark with u held: the ZOH of A, B frozen at the start misses
    the exact flow by O(h²), frozen at the predicted midpoint by O(h³)."""
    from fsw.laws.sample_point import SamplePoint
    from fsw.plants.benchmark2d import Benchmark2D

    plant = Benchmark2D()
    x, u = np.array([1.0, -1.0]), np.array([-0.4, 0.3])
    errors = {"start": [], "midpoint": []}
    for h in (0.04, 0.02, 0.01):
        truth = solve_ivp(lambda t, y: plant.f(y) + plant.B(y) @ u, (0.0, h), x,
                          rtol=1e-13, atol=1e-15).y[:, -1]
        for how in errors:
            point = SamplePoint(plant, h, how)
            point.commanded(u)
            at = point.state(x)
            f = np.zeros((4, 4))
            f[:2, :2], f[:2, 2:] = plant.A(at), plant.B(at)
            e = sla.expm(f * h)
            errors[how].append(np.linalg.norm(e[:2, :2] @ x + e[:2, 2:] @ u - truth))
    for how, order in (("start", 2), ("midpoint", 3)):
        ratios = np.array(errors[how][:-1]) / np.array(errors[how][1:])
        assert np.all(np.abs(np.log2(ratios) - order) < 0.25), (how, ratios)
    assert errors["midpoint"][-1] < 0.05 * errors["start"][-1]


def test_a_bad_freeze_point_is_named():
    from config.scenario import load_scenario
    from fsw.errors import ConfigError

    with pytest.raises(ConfigError, match="discrete_freeze.*'end'"):
        load_scenario("benchmark2d", {"discrete": True, "discrete_freeze": "end"})


def test_a_discrete_log_verifies_bit_for_bit(capsys, tmp_path):
    from sim.app.main import main

    summary = _run(capsys, "benchmark2d", "--set", "discrete=true", "--set", "tf=0.3",
                   "--out-dir", str(tmp_path))
    assert main(["verify", summary["log"]["path"], "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] and report["cycles_compared"] == summary["cycles"]


@pytest.mark.parametrize("rate", [50, 10])
def test_the_rlv_lands_without_chatter_with_both_discrete_laws(tmp_path, rate):
    """Downrange-scheduled: sampled in X over one row (20 ft); the horizon after a sample is
    counted exactly (P0 carried between rows, a short last sample), so the terminal α̇ does not
    flip sign cycle after cycle (with the nearest row's count: 19–31 sign changes)."""
    from config.scenario import load_scenario
    from sim.engine.run import run_scenario

    for law in ("thetad", "fsdre"):
        res = run_scenario(load_scenario("rlv", {"discrete": True, "controller": law,
                                                 "rate": rate}), tmp_path / f"{law}.npz")
        assert res.outcome["touchdown"]["ok"], (law, res.outcome["touchdown"])
        u = res.u[:, 0]
        tail = u[res.t_ns[:-1] * 1e-9 >= res.t_ns[-2] * 1e-9 - 3.0]
        signs = np.sign(tail[tail != 0.0])
        assert np.count_nonzero(np.diff(signs)) <= 2, law
        if law == "fsdre":
            assert np.max(np.abs(tail)) <= 0.05


def test_between_rows_p0_is_carried_continuously_and_both_paths_agree():
    from config.plan import settings_of
    from config.scenario import load_scenario
    from sim.engine.run import design_for

    sc = load_scenario("rlv", {"discrete": True})
    table = design_for(sc)
    laws = {kernel: DiscreteThetaDLaw(sc.plant, table, settings_of(
        load_scenario("rlv", {"discrete": True, "kernel": kernel}))) for kernel in ("numba", "numpy")}
    dt, rows = table.dt_ns, table.arrays["T0"]
    for law in laws.values():
        assert np.array_equal(law.p_next(500, 500 * dt), rows[501])          # on a row
        near_start = law.p_next(500, 500 * dt + 1)                           # δ → 0
        near_end = law.p_next(500, 501 * dt - 1)                             # δ → h
        assert np.allclose(near_start, rows[501], rtol=1e-6)
        assert np.allclose(near_end, rows[502], rtol=1e-6)
    s = 900 * dt + dt // 3
    assert np.allclose(laws["numba"].p_next(900, s), laws["numpy"].p_next(900, s), rtol=1e-10)


@pytest.mark.parametrize("scenario, overrides", [
    ("benchmark2d", {"discrete": True, "dt": 0.05, "x0": [10.0, 10.0]}),   # the guard trips
    ("j2formation", {"discrete": True, "dt": 100.0, "horizon": "0.2T"}),   # reference model
])
def test_the_compiled_step_is_the_readable_one(scenario, overrides):
    """The compiled discrete step gives the reference path's command, shares and norms to
    ≤ 1e-9 relative on the rows and states of a run."""
    from config.plan import settings_of
    from config.scenario import load_scenario
    from config.plan import plan_of
    from sim.engine.boot import initial_state
    from sim.engine.run import design_for

    sc = load_scenario(scenario, overrides)
    table = design_for(sc)
    x0 = initial_state(plan_of(sc))
    laws = {kernel: DiscreteThetaDLaw(sc.plant, table, settings_of(
        load_scenario(scenario, {**overrides, "kernel": kernel}))) for kernel in ("numba", "numpy")}
    rng = np.random.default_rng(5)
    for k in (0, table.cycles // 2, table.cycles - 1):
        x = x0 * (1.0 + 0.1 * rng.normal(size=x0.shape))
        fast, slow = (laws[kernel].step(k, x) for kernel in ("numba", "numpy"))
        scale = np.abs(slow.u).max()
        assert fast.guard == slow.guard and fast.terms_used == slow.terms_used
        assert np.allclose(fast.u, slow.u, rtol=1e-9, atol=1e-12 * scale)
        assert np.allclose(fast.contributions, slow.contributions, rtol=1e-8, atol=1e-11 * scale)
        assert np.allclose(fast.term_norms, slow.term_norms, rtol=1e-9)


@pytest.mark.parametrize("scenario, overrides", [
    ("benchmark2d", {"discrete": True, "dt": 0.05}),
    ("benchmark2d", {"discrete": True, "dt": 0.05, "discrete_freeze": "start"}),
    ("j2formation", {"discrete": True, "dt": 100.0, "horizon": "0.2T"}),   # reference model
])
def test_the_one_call_native_step_is_the_callback_step_to_the_bit(scenario, overrides):
    """With the plant's compiled A and B (fsw.native.sdc) the sample point, A, B and the
    series run in one compiled call; the commands equal the path that calls plant.A and
    plant.B from Python, bit for bit, cycle after cycle (the prediction holds each law's own
    last command)."""
    from config.plan import settings_of
    from config.scenario import load_scenario
    from config.plan import plan_of
    from sim.engine.boot import initial_state
    from sim.engine.run import design_for

    sc = load_scenario(scenario, overrides)
    table = design_for(sc)
    x0 = initial_state(plan_of(sc))
    assert sc.plant.native_sdc() is not None
    native = DiscreteThetaDLaw(sc.plant, table, settings_of(sc))
    original = type(sc.plant).native_sdc
    type(sc.plant).native_sdc = lambda self: None
    try:
        callback = DiscreteThetaDLaw(sc.plant, table, settings_of(sc))
    finally:
        type(sc.plant).native_sdc = original
    assert native._series == native._series_native
    assert callback._series == callback._series_numba
    rng = np.random.default_rng(3)
    for k in range(0, table.cycles, max(1, table.cycles // 7)):
        x = x0 * (1.0 + 0.05 * rng.normal(size=x0.shape))
        a, b = native.step(k, x), callback.step(k, x)
        assert np.array_equal(a.u, b.u) and np.array_equal(a.contributions, b.contributions)
        assert np.array_equal(a.term_norms, b.term_norms) and a.guard == b.guard


@pytest.mark.parametrize("scenario, overrides", [
    ("benchmark2d", {}), ("j2formation", {}), ("j2formation", {"plant_params": {"rank_one": 1.0}}),
    ("rlv", {}), ("rlv5", {})])
def test_the_compiled_sdc_entries_are_the_plants_a_and_b(scenario, overrides):
    """Bit for bit, on states around the scenario's start (and at γ = 0, h = 0 for the RLV's
    removable singularities); on the numpy model there is none."""
    from config.scenario import load_scenario
    from fsw.native.sdc import call_sdc
    from numba import njit
    from config.plan import plan_of
    from sim.engine.boot import initial_state

    @njit
    def evaluate(address, x, ctx, out):
        call_sdc(address, x, ctx, out)

    sc = load_scenario(scenario, overrides)
    plant = sc.plant
    x0 = initial_state(plan_of(sc))
    plant.select_model_kernel("numba")
    sdc = plant.native_sdc()
    rng = np.random.default_rng(1)
    states = [x0 * (1.0 + 0.1 * rng.normal(size=x0.shape)) for _ in range(4)]
    if scenario.startswith("rlv"):
        states += [np.where(np.arange(plant.n) == i, 0.0, x0) for i in (1, 2)]
    for x in states:
        a, b = np.empty((plant.n, plant.n)), np.empty((plant.n, plant.m))
        evaluate(sdc.addresses[0], x, sdc.ctx, a)
        evaluate(sdc.addresses[1], x, sdc.ctx, b)
        assert np.array_equal(a, plant.A(x)) and np.array_equal(b, plant.B(x)), x
    plant.select_model_kernel("numpy")
    assert plant.native_sdc() is None


def test_j2_at_100_s_updates_tracks_to_millimetres_with_the_sampled_reference_model(capsys,
                                                                                   tmp_path):
    """The J2 table samples the model linearized on the PCO along the predicted chief (a
    time-varying Φ0_k, Γ0_k and a feed-forward correction per interval): at 100 s updates the
    discrete θ-D ends within 5 cm (here ~2 mm), the continuous law held over 100 s ~2 m away."""
    from fsw.gains import table as gain_table

    out = ["--no-log", "--out-dir", str(tmp_path), "--set", 'horizon="0.6T"', "--set", "dt=100"]
    cont = _run(capsys, "j2formation", *out)["tracking"]["position_error_m"]
    disc = _run(capsys, "j2formation", "--set", "discrete=true", *out)
    assert disc["tracking"]["position_error_m"] < 0.05 < 1.0 < cont
    table = gain_table.load(disc["gain_table"]["path"])
    assert table.meta["sampled_model"] == "reference"
    phi = table.arrays["phi0"]
    assert not np.allclose(phi[0], phi[-1], rtol=1e-6)        # time-varying along the orbit
    assert np.all(np.linalg.norm(table.arrays["du_ff"], axis=1) > 0.0)


def test_the_compiled_exponential_and_hold_match_scipy(rng):
    from fsw.gains.sampling import zoh as zoh_scipy
    from fsw.laws.thetad_discrete_kernel import expm13, zoh

    for scale in (0.01, 1.0, 30.0):                 # no scaling, some, many squarings
        a = rng.normal(size=(6, 6)) * scale / 6
        b = rng.normal(size=(6, 3))
        assert np.allclose(expm13(a), sla.expm(a), rtol=1e-12, atol=1e-12 * np.abs(sla.expm(a)).max())
        for h in (0.05, 1.0, 100.0 / max(scale, 1.0)):
            phi, gamma = zoh(a, b, h)
            ref_phi, ref_gamma = zoh_scipy(a, b, h)
            assert np.allclose(phi, ref_phi, rtol=1e-11, atol=1e-12 * np.abs(ref_phi).max())
            assert np.allclose(gamma, ref_gamma, rtol=1e-11, atol=1e-12 * np.abs(ref_gamma).max())


def test_every_pade_degree_of_the_compiled_hold_matches_scipy(rng):
    """The compiled hold picks Padé 3, 5, 7, 9 (no scaling) or 13 (scaling) by the 1-norm of
    [A B; 0 0] h; each band is checked against scipy."""
    from fsw.gains.sampling import zoh as zoh_scipy
    from fsw.laws.thetad_discrete_kernel import zoh

    for n, m in ((2, 2), (6, 3)):
        a, b = rng.normal(size=(n, n)), rng.normal(size=(n, m))
        norm = np.abs(np.hstack([a, b])).sum(axis=0).max()
        for target in (0.01, 0.2, 0.9, 2.0, 5.0, 40.0):
            h = target / norm
            phi, gamma = zoh(a, b, h)
            ref_phi, ref_gamma = zoh_scipy(a, b, h)
            assert np.allclose(phi, ref_phi, rtol=1e-12, atol=1e-13 * np.abs(ref_phi).max())
            assert np.allclose(gamma, ref_gamma, rtol=1e-12, atol=1e-13 * np.abs(ref_gamma).max())


def test_the_two_body_compiled_entries_agree_with_numpy_to_rounding():
    """Its numpy A takes |r| from np.linalg.norm (a BLAS sum), the compiled one from a loop:
    equal to a few ulps, not to the bit (docs/plant_api.md)."""
    from fsw.native.sdc import call_sdc
    from fsw.plants.two_body import TwoBody
    from numba import njit

    @njit
    def evaluate(address, x, ctx, out):
        call_sdc(address, x, ctx, out)

    plant = TwoBody()
    plant.select_model_kernel("numba")
    sdc = plant.native_sdc()
    rng = np.random.default_rng(2)
    for _ in range(50):
        x = rng.normal(size=6)
        a, b = np.empty((6, 6)), np.empty((6, 3))
        evaluate(sdc.addresses[0], x, sdc.ctx, a)
        evaluate(sdc.addresses[1], x, sdc.ctx, b)
        assert np.allclose(a, plant.A(x), rtol=1e-14, atol=0.0)
        assert np.array_equal(b, plant.B(x))

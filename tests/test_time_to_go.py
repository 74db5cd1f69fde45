"""The time-to-go between gain rows (docs/method.md, "Time-to-go"; issue: RLV terminal chatter).

The RLV's table has a row every 20 ft of downrange and the 50 Hz loop flies ~5.5 ft a cycle, so a
frame lies between rows. Taking the nearest row's time-to-go (``time_to_go = "row"``, the old
behaviour) gives a gain designed for up to 10 ft more or less horizon than is left; near X_f,
where the Riccati solution changes fastest, that error flips the α̇ command's sign cycle after
cycle. The exact time-to-go (``"exact"``, default) removes it for both laws.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from config.plan import settings_of
from config.scenario import load_scenario
from fsw.gains import table as gain_table
from fsw.laws.thetad import ROW_SUBSTEPS, ThetaDLaw, t0_from_row
from sim.engine.run import design_for, run_scenario


def _terminal(res, seconds=3.0):
    """(max |α̇| rad/s, sign changes of α̇) over the run's last ``seconds``."""
    u = res.u[:, 0]
    t = res.t_ns[:-1] * 1e-9
    tail = u[t >= t[-1] - seconds]
    signs = np.sign(tail[tail != 0.0])
    return float(np.max(np.abs(tail))), int(np.count_nonzero(np.diff(signs)))


@pytest.fixture(scope="module")
def rlv_gains(tmp_path_factory):
    path = tmp_path_factory.mktemp("ttg") / "rlv.npz"
    gain_table.save(design_for(load_scenario("rlv", {})), path)
    return path


@pytest.mark.parametrize("rate", [50, 10])
def test_the_exact_time_to_go_removes_the_terminal_chatter_of_both_laws(rlv_gains, rate):
    runs = {(law, ttg): run_scenario(load_scenario("rlv", {"controller": law, "rate": rate,
                                                           "time_to_go": ttg}),
                                     rlv_gains, design=False)
            for law in ("thetad", "fsdre") for ttg in ("exact", "row")}
    for res in runs.values():
        assert res.outcome["touchdown"]["ok"]
    fsdre_peak, fsdre_flips = _terminal(runs["fsdre", "exact"])
    assert fsdre_peak <= 0.05 and fsdre_flips <= 2            # was 0.5–0.6 rad/s, 6–29 flips
    thetad_peak, thetad_flips = _terminal(runs["thetad", "exact"])
    assert thetad_flips <= 2 and thetad_peak < 1.0            # was 1.0–1.4 rad/s, 8–25 flips
    # the cause: the same runs with the nearest row's time-to-go chatter
    assert _terminal(runs["fsdre", "row"])[1] > 5 and _terminal(runs["fsdre", "row"])[0] > 0.3
    assert _terminal(runs["thetad", "row"])[1] > 5


def test_t0_between_rows_is_the_riccati_solution_there():
    """Between two rows T0 matches the Riccati solution integrated directly from the row (DOP853,
    rtol 1e-13, read at its end point): ≤ 1e-11 relative away from X_f, ≤ 1e-4 in the last rows
    where T0 changes by 15–35 % a row; on a row it is that row itself; the compiled twin agrees
    with the readable one. (The odd rows of a table designed on a grid twice as fine are no
    reference at this level: they are the design's dense output at rtol 1e-12, measured up to
    1.9e-8 away from the direct solution, and their last bits move with the BLAS kernels.)"""
    from scipy.integrate import solve_ivp

    from fsw.laws.thetad import dre_slope

    coarse = design_for(load_scenario("rlv", {}))
    t0c = coarse.arrays["T0"]
    a0, q = coarse.arrays["a0"], coarse.arrays["q"]
    g0w = coarse.arrays["g0"] @ coarse.arrays["r_inv"] @ coarse.arrays["g0"].T
    n = a0.shape[0]

    def error(k, ds=10.0):
        mid = t0_from_row(t0c[k], ds, 20.0 / ROW_SUBSTEPS, a0, g0w, q)
        sol = solve_ivp(lambda s, y: dre_slope(y.reshape(n, n), a0, g0w, q).ravel(), (0.0, ds),
                        t0c[k].ravel(), method="DOP853", rtol=1e-13,
                        atol=1e-14 * np.abs(t0c[k]).max())
        exact = sol.y[:, -1].reshape(n, n)
        return np.linalg.norm(mid - exact) / np.linalg.norm(exact)
    assert max(error(k) for k in (0, 300, 500, 900)) < 1e-11
    assert max(error(k) for k in (990, 995, 998, 999)) < 1e-4        # 999: the last 20 ft
    plant = load_scenario("rlv", {}).plant
    laws = {kernel: ThetaDLaw(plant, coarse, settings_of(load_scenario("rlv", {"kernel": kernel})))
            for kernel in ("numba", "numpy")}
    for law in laws.values():
        on_row, at_end = law.t0_at(3, 3 * coarse.dt_ns), law.t0_at(999, coarse.tf_ns)
        assert np.shares_memory(on_row, t0c) and np.array_equal(on_row, t0c[3])   # the row
        assert np.array_equal(at_end, t0c[1000])                                # X_f: S_f
    for s in (998 * coarse.dt_ns + coarse.dt_ns // 3, 999 * coarse.dt_ns + 2 * coarse.dt_ns // 3):
        compiled, readable = (laws[k].t0_at(998, s).copy() for k in ("numba", "numpy"))
        assert np.allclose(compiled, readable, rtol=1e-13, atol=0.0)
        assert not np.array_equal(compiled, t0c[998])


def test_time_scheduled_runs_are_unchanged_by_the_key(tmp_path):
    """On a time-scheduled plant the frames fall on the rows: both settings give the same bits."""
    gains = tmp_path / "g.npz"
    a = run_scenario(load_scenario("benchmark2d", {"tf": 0.5}), gains)
    b = run_scenario(load_scenario("benchmark2d", {"tf": 0.5, "time_to_go": "row"}), gains,
                     design=False)
    assert np.array_equal(a.u, b.u)


def test_the_one_call_step_takes_t0_where_t0_at_does(rlv_gains):
    """The native law step takes T0 inside its compiled call (``thetad_step_native``): at grid
    points, between rows and at X_f its commands are, to the bit, those of the law that takes
    T0 from :meth:`ThetaDLaw.t0_at` and calls A, B from Python (the RLV's A and B are the same
    expressions in both)."""
    table = gain_table.load(rlv_gains)
    plant = load_scenario("rlv", {}).plant
    laws = {kernel: ThetaDLaw(plant, table, settings_of(load_scenario("rlv", {"sdc_kernel": kernel})))
            for kernel in ("numba", "numpy")}
    assert laws["numba"]._native is not None and laws["numpy"]._native is None
    rng = np.random.default_rng(13)
    x0 = load_scenario("rlv", {}).x0
    dt = table.dt_ns
    positions = [None, 0, 3 * dt, 500 * dt + dt // 3, 999 * dt + 2 * dt // 3, table.tf_ns,
                 *(int(s) for s in rng.integers(0, table.tf_ns, 40))]
    for s_ns in positions:
        k = 7 if s_ns is None else min((s_ns + dt // 2) // dt, table.cycles - 1)
        x = x0 * (1.0 + 0.02 * rng.standard_normal(x0.shape))
        native, python = (laws[kernel].step(k, x, s_ns=s_ns) for kernel in ("numba", "numpy"))
        assert np.array_equal(native.u, python.u), s_ns
        assert np.array_equal(native.contributions, python.contributions), s_ns
        assert native.terms_used == python.terms_used and native.guard == python.guard


def test_a_negative_time_to_go_position_is_refused_by_both_paths(rlv_gains):
    table = gain_table.load(rlv_gains)
    plant = load_scenario("rlv", {}).plant
    for kernel in ("numba", "numpy"):
        law = ThetaDLaw(plant, table, settings_of(load_scenario("rlv", {"sdc_kernel": kernel})))
        with pytest.raises(ValueError, match="s_ns = -5: expected 0"):
            law.step(0, load_scenario("rlv", {}).x0, s_ns=-5)


@pytest.mark.parametrize("time_to_go, off_grid", [("exact", True), ("row", False)])
def test_the_boot_warms_the_carry_of_t0_between_rows(monkeypatch, time_to_go, off_grid):
    """The first frame between two rows pays no compilation: the boot's warm-up steps once
    half a row past row 0, where the law carries T0 from the row (a kernel of its own on the
    path without compiled A, B: compiled per (n, m), ~4–6 s the first time on a machine)."""
    from fsw.executive.flight_software import FlightSoftware
    from fsw.laws.thetad import ThetaDSettings
    from tests.conftest import LinearPlant, design_for_plant

    plant = LinearPlant()
    table = design_for_plant(plant, n_terms=3)
    positions = []
    step = ThetaDLaw.step

    def recording(self, k, x, max_terms=None, feedback=None, s_ns=None):
        positions.append(s_ns)
        return step(self, k, x, max_terms, feedback, s_ns)

    monkeypatch.setattr(ThetaDLaw, "step", recording)
    settings = ThetaDSettings(sdc_kernel="numpy", time_to_go=time_to_go)
    FlightSoftware(plant, table, "thetad", settings)
    between = [s for s in positions if s is not None and s % table.dt_ns]
    assert bool(between) is off_grid

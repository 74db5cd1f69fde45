"""The compiled flight cycle of the θ-D law (``ThetaDLaw.grid_step``): the frame's gain row and
time-to-go found inside the law's compiled step, the same integers and the same bits as the
readable path (``FlightSoftware.grid_of`` then ``ThetaDLaw.step``)."""

from __future__ import annotations

import numpy as np
import pytest

from config.assembly import build_executive
from sim.engine.run import design_for
from config.scenario import load_scenario
from fsw.interfaces import SensorFrame
from fsw.laws import thetad_kernel


@pytest.fixture(scope="module")
def executives():
    """An executive of each scenario (its table designed once), by name."""
    out = {}
    for name in ("benchmark2d", "rlv", "j2formation"):
        sc = load_scenario(name, {})
        out[name] = (sc, design_for(sc))
    return out


def _fresh(executives, name, fused=True, **sets):
    """A new executive; its ticks take the groups' tasks (not the compiled tick,
    tests/test_compiled_tick.py), with the law's grid step when ``fused``, else without."""
    sc, table = executives[name]
    ex = build_executive(load_scenario(name, sets) if sets else sc, table)
    ex._compiled = None
    if not fused:
        ex.fsw._grid_step = None
    return ex


def test_the_compiled_grid_position_is_grid_of_to_the_integer(executives):
    rng = np.random.default_rng(11)
    for name in ("benchmark2d", "rlv"):
        fsw = _fresh(executives, name).fsw
        dt, last, tf = fsw._dt_ns, fsw._last_row, fsw._tf_ns
        for _ in range(2000):
            if name == "rlv":            # schedule values: random, on rows, and half-way
                s = float(rng.uniform(-0.1, 1.1) * tf * 1e-9)
                if rng.random() < 0.3:
                    s = (int(rng.integers(-2, last + 3)) + rng.choice([0.0, 0.5])) * dt * 1e-9
                frame = SensorFrame(int(rng.integers(0, 10**12)), np.zeros(4), True, s)
            else:
                frame = SensorFrame(int(rng.integers(-dt, tf + 3 * dt)), np.zeros(2), True)
            has = frame.schedule is not None
            status, k, s_ns = thetad_kernel.grid_position(
                frame.t_ns, frame.schedule if has else 0.0, has, dt, last, tf)
            assert status == thetad_kernel.GRID_OK
            assert (k, s_ns) == fsw.grid_of(frame), frame


def test_the_compiled_cycle_serves_where_nothing_runs_between_row_and_step(executives):
    assert _fresh(executives, "benchmark2d").fsw._grid_step is not None
    assert _fresh(executives, "rlv").fsw._grid_step is not None
    assert _fresh(executives, "j2formation").fsw._grid_step is None   # its prepare runs between
    assert _fresh(executives, "benchmark2d", guard="hold").fsw._grid_step is None
    assert _fresh(executives, "benchmark2d", sdc_kernel="numpy").fsw._grid_step is None


@pytest.mark.parametrize("name", ["benchmark2d", "rlv"])
def test_the_compiled_cycle_gives_the_readable_paths_bits(executives, name):
    """Frames on and between rows, invalid and stale frames, a non-finite state, an anytime
    budget that plans fewer terms (predicted, never measured over: no slip, so no inflation
    that would depend on this machine's timing): the same commands, terms, rows and events."""
    from fsw.budget import CycleBudget

    rng = np.random.default_rng(5)
    sc, table = executives[name]
    runs = []
    for fused in (True, False):
        ex = _fresh(executives, name, fused)
        ex.fsw.budget = CycleBudget(10**9, "anytime", base_ns=10**8, per_term_ns=10**8)
        x0 = np.asarray(sc.plant.defaults["x0"], float)
        rng = np.random.default_rng(5)
        for i in range(300):
            x = x0 * (1.0 + 0.05 * rng.standard_normal(x0.shape[0]))
            if i % 37 == 5:
                x[0] = np.nan
            t = i * ex.scheduler.base_tick_ns + (0 if i % 11 else 1)
            if i % 53 == 7:
                t -= ex.scheduler.base_tick_ns                     # stale
            schedule = None if name != "rlv" else float(i * 5.3 + rng.uniform(0, 1))
            ex.fsw.budget.budget_ns = (15, 25, 100)[i % 3] * 10**7    # plans 1, 2, all terms
            ex.tick(SensorFrame(t, x, i % 29 != 3, schedule))
        runs.append(ex.records)
    fused, readable = runs
    for column in ("u", "contributions", "term_norms", "gain_cycle", "terms_used",
                   "terms_planned"):
        assert np.asarray(fused.column(column)).tobytes() == \
            np.asarray(readable.column(column)).tobytes(), column
    assert list(fused.column("event")) == list(readable.column("event"))
    assert list(fused.column("guard")) == list(readable.column("guard"))
    assert {1, 2} < set(fused.column("terms_planned"))               # the budget bit


def test_a_frame_the_compiled_grid_cannot_place_takes_the_readable_path(executives):
    """A non-finite schedule value: the compiled cycle evaluates nothing, and the readable
    path reports the frame as it always has."""
    ex = _fresh(executives, "rlv")
    x = np.asarray(executives["rlv"][0].plant.defaults["x0"], float)
    assert ex.fsw.law.grid_step(0, float("nan"), x, 3, None, ex.fsw._last_row, ex.fsw._tf_ns,
                                True) is None
    with pytest.raises(ValueError, match="NaN"):
        ex.fsw.on_sensor(SensorFrame(0, x, True, float("nan")))

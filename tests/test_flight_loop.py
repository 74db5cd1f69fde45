"""The flight executive (rate groups, modes), pacing modes and lockstep."""

import time

import numpy as np
import pytest

from fsw.executive.budget import CycleBudget
from fsw.errors import ConfigError
from fsw.executive.flight_executive import FlightExecutive
from fsw.executive.flight_software import FlightSoftware
from fsw.interfaces import SensorFrame
from fsw.laws.thetad import ThetaDSettings
from sim.engine.run import run_scenario
from sim.engine.links import LockstepTimeout, ThreadLockstep
from sim.engine.pacing import Pacer
from config.scenario import load_scenario
from tests.conftest import StateDependentB, design_for_plant


def _executive(**kwargs):
    plant = StateDependentB()
    table = design_for_plant(plant, n_terms=3)      # dt = 10 ms: 100 Hz control
    fsw = FlightSoftware(plant, table, "thetad", ThetaDSettings(), budget=CycleBudget(10**7))
    return FlightExecutive(fsw, **kwargs), table


def test_rate_groups_run_in_the_declared_order_at_their_rates():
    ex, table = _executive(telemetry_rate_hz=10.0, mode_rate_hz=50.0)
    order = ex.scheduler.execution_order()
    assert order[:3] == [(0, "modes", "mode_logic"), (0, "control", "control_law"),
                         (0, "telemetry", "publish_counters")]
    for k in range(25):
        ex.tick(SensorFrame(k * table.dt_ns, np.array([0.2, 0.0])))
    assert len(ex.records) == 25                       # control every tick
    assert [s.cycle for s in ex.telemetry] == [0, 10, 20]
    assert ex.telemetry[-1].cycles == 21


def test_rates_that_do_not_divide_the_control_rate_are_rejected():
    with pytest.raises(ConfigError, match="does not divide the base rate 100 Hz"):
        _executive(telemetry_rate_hz=30.0)


def test_modes_boot_active_safe_and_back():
    ex, table = _executive(safe_after_invalid=3)
    frames = ([False] * 2) + [True] * 3 + [False] * 4 + [True] * 2
    cmds = [ex.tick(SensorFrame(k * table.dt_ns, np.array([0.3, 0.1]), valid=v))
            for k, v in enumerate(frames)]
    path = [(c.old, c.new) for c in ex.modes.changes]
    assert path == [("boot", "active"), ("active", "safe"), ("safe", "active")]
    assert ex.modes.changes[1].cycle == 7               # the third invalid frame
    assert np.array_equal(cmds[0].u, [0.0]) and np.array_equal(cmds[7].u, [0.0])
    assert ex.records[2].event == "none" and ex.records[7].event == "mode_command"
    assert ex.records[5].event == "invalid_input"       # active: hold until SAFE
    assert np.array_equal(cmds[5].u, cmds[4].u)


def test_realtime_pacing_follows_the_wall_clock():
    pacer = Pacer("realtime", period_ns=2_000_000, accel=2.0, cycles=50)   # 1 ms wall period
    pacer.start()
    t0 = time.perf_counter()
    for k in range(50):
        pacer.wait(k)
    elapsed = time.perf_counter() - t0
    assert 0.049 <= elapsed < 0.2
    stats = pacer.stats()
    assert set(stats) >= {"late_cycles", "jitter_p99_us"} and stats["jitter_p99_us"] >= 0


def test_realtime_and_lockstep_give_the_fast_bits(tmp_path):
    base = {"tf": 0.3}
    fast = run_scenario(load_scenario("benchmark2d", base), tmp_path / "f.npz")
    rt = run_scenario(load_scenario("benchmark2d", {**base, "pacing": "realtime", "accel": 4.0}),
                      tmp_path / "r.npz")
    ls = run_scenario(load_scenario("benchmark2d", {**base, "pacing": "lockstep"}),
                      tmp_path / "l.npz")
    for other in (rt, ls):
        assert np.array_equal(other.u, fast.u) and np.array_equal(other.x, fast.x)
    assert "late_cycles" in rt.pacing_stats and "lockstep_rtt_p99_us" in ls.pacing_stats


class _Stuck:
    """A flight segment that never answers."""

    def step(self, frames):
        time.sleep(10)


def test_lockstep_times_out_cleanly():
    link = ThreadLockstep(_Stuck(), timeout_s=0.05)
    with pytest.raises(LockstepTimeout, match="no command for cycle 0"):
        link.exchange({None: SensorFrame(0, np.zeros(2))}, 0)


def test_truth_rate_must_be_a_multiple_of_the_flight_rate(tmp_path):
    from config.plan import plan_of
    assert plan_of(load_scenario("benchmark2d", {"truth_rate": 8000})).clock.truth_substeps == 8
    with pytest.raises(ConfigError, match="not an integer multiple"):
        plan_of(load_scenario("benchmark2d", {"truth_rate": 1500}))

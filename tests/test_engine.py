"""The one cycle engine: observers attached by configuration, formations under their
executives, lockstep for every kind, and the HIL link's refusals."""

from __future__ import annotations

import gc

import numpy as np
import pytest

from config.scenario import load_scenario
from fsw.errors import ConfigError
from sim.engine.formation_run import run_consensus
from sim.engine.observers import OBSERVERS, register_observer
from sim.engine.run import run_scenario


class CountingObserver:
    """A sink written in a test: one file's worth of code plus configuration."""

    instances: list["CountingObserver"] = []

    @staticmethod
    def check(cfg, ctx):
        if cfg.get("refuse"):
            raise ConfigError("counting observer: refused")

    def __init__(self, cfg, ctx):
        self.cycles, self.events, self.outcomes, self.closed = [], [], None, False
        self.frozen = []
        self.vehicles = [v.name for v in ctx.vehicles]
        CountingObserver.instances.append(self)

    def on_cycle(self, k, t_ns, cycle):
        self.frozen.append(gc.get_freeze_count())
        self.cycles.append((k, t_ns, [c.name for c in cycle],
                            [None if c.command is None else c.command.u.copy() for c in cycle]))

    def on_event(self, k, t_ns, kind, detail, vehicle=None):
        self.events.append((k, kind, vehicle))

    def finish(self, run, outcomes):
        self.outcomes = dict(outcomes)
        return {"counted": len(self.cycles)}

    def close(self):
        self.closed = True


@pytest.fixture(scope="module", autouse=True)
def counting():
    register_observer("count", CountingObserver)
    yield
    OBSERVERS.pop("count")


def test_a_new_sink_is_attached_by_configuration_and_sees_every_cycle(tmp_path):
    CountingObserver.instances.clear()
    res = run_scenario(load_scenario("benchmark2d", {"tf": 0.05}), tmp_path / "g.npz",
                       outputs={"count": {}})
    obs = CountingObserver.instances[-1]
    assert len(obs.cycles) == res.u.shape[0] == 50 and obs.closed
    assert [k for k, *_ in obs.cycles] == list(range(50))
    assert all(np.array_equal(u[0], res.u[k]) for k, _, _, u in obs.cycles)
    outcome = obs.outcomes[None]
    assert "mode" in [kind for _, kind, _ in obs.events] and set(obs.outcomes) == {None}
    assert (outcome["state_cost"], outcome["control_cost"]) == (res.state_cost, res.control_cost)
    assert outcome["terminal_cost"] == res.terminal_cost and outcome["cost"] == res.cost
    assert list(outcome["final_state"].values()) == list(res.x_final)
    assert res.log == {"counted": 50}
    # the cycles ran with the boot's heap frozen out of the collector, handed back after
    assert min(obs.frozen) > 0 and gc.get_freeze_count() == 0


def test_a_sink_refusing_its_settings_stops_the_run_before_anything_opens(tmp_path):
    log = tmp_path / "run.mcap"
    with pytest.raises(ConfigError, match="counting observer: refused"):
        run_scenario(load_scenario("benchmark2d", {"tf": 0.05}), tmp_path / "g.npz",
                     outputs={"mcap": {"path": log}, "count": {"refuse": True}})
    assert not log.exists()
    with pytest.raises(ConfigError, match="unknown \\['nowhere'\\]"):
        run_scenario(load_scenario("benchmark2d", {"tf": 0.05}), tmp_path / "g.npz",
                     outputs={"nowhere": {}})


def test_formation_followers_run_under_their_executives(tmp_path):
    """A long dropout sends the follower to SAFE (zero command, law not run), as for one vehicle."""
    CountingObserver.instances.clear()
    sc = load_scenario("consensus", {"tf": 0.5, "faults": [
        {"kind": "sensor_dropout", "vehicle": "sat3", "start_s": 0.1, "end_s": 0.2}]})
    res = run_consensus(sc, tmp_path / "g.npz", outputs={"count": {}})
    modes = res.extra["modes"]
    assert [c.new for c in modes["sat3"]] == ["active", "safe", "active"]
    assert [c.new for c in modes["sat2"]] == ["active"]
    safe = [k for k, r in enumerate(res.records[1]) if r.event == "mode_command"]
    assert safe and np.all(res.u[safe, 1] == 0.0)
    obs = CountingObserver.instances[-1]
    assert obs.vehicles == ["leader", "sat2", "sat3", "sat4"]
    assert obs.cycles[0][2] == ["leader", "sat2", "sat3", "sat4"] and obs.cycles[0][3][0] is None
    assert set(obs.outcomes) == {"sat2", "sat3", "sat4"}


def test_lockstep_gives_a_formation_the_same_bits_as_fast(tmp_path):
    fast = run_consensus(load_scenario("consensus", {"tf": 0.2}), tmp_path / "g.npz")
    lock = run_consensus(load_scenario("consensus", {"tf": 0.2, "pacing": "lockstep"}),
                         tmp_path / "g.npz", design=False)
    assert np.array_equal(fast.u, lock.u) and fast.cost == lock.cost


def test_hil_refuses_a_cpu_overload_it_cannot_inject(tmp_path):
    from sim.engine.hil import check_hil_scenario

    with pytest.raises(ConfigError, match="cpu_overload"):
        check_hil_scenario(load_scenario("benchmark2d", {"faults": [
            {"kind": "cpu_overload", "extra_us": 10}]}))


def test_a_formation_refuses_mavlink_framing(tmp_path):
    with pytest.raises(ConfigError, match="--mavlink: a multi-vehicle"):
        run_consensus(load_scenario("consensus", {"tf": 0.05}), tmp_path / "g.npz",
                      outputs={"mavlink": {"target": f"tlog:{tmp_path / 'c.tlog'}"}})

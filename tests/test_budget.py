"""The compute budget: slips, throttled events, and the overrun policies, with a slow law."""

import time

import numpy as np
import pytest

from fsw.executive.budget import CycleBudget
from fsw.errors import ConfigError
from fsw.executive.flight_software import FlightSoftware
from fsw.interfaces import SensorFrame
from fsw.laws.base import GUARD_NONE, StepResult
from fsw.laws.thetad import ThetaDSettings
from tests.conftest import StateDependentB, design_for_plant


class SlowLaw:
    """Test double: each series term costs ``term_s`` seconds of sleep."""

    name = "slow"

    def __init__(self, n_terms, term_s):
        self.n_terms = n_terms
        self.term_s = term_s
        self.calls = []

    def reset(self):
        pass

    def step(self, k, x, max_terms=None, feedback=None, s_ns=None):
        used = self.n_terms if max_terms is None else max_terms
        self.calls.append(used)
        time.sleep(self.term_s * used)
        contributions = np.zeros((self.n_terms, 1))
        contributions[:used, 0] = 1.0
        return StepResult(np.array([float(used)]), contributions, used, np.zeros(self.n_terms),
                          GUARD_NONE)


def _fsw(budget, law):
    plant = StateDependentB()
    table = design_for_plant(plant, n_terms=3)
    return FlightSoftware(plant, table, "thetad", ThetaDSettings(), budget=budget, law=law)


def _frames(count, dt_ns=10_000_000):
    return [SensorFrame(t_ns=i * dt_ns, x=np.array([0.1, 0.0])) for i in range(count)]


def test_slow_law_slips_and_events_are_throttled():
    budget = CycleBudget(budget_ns=1_000_000, overrun="none", warn_every=5)
    fsw = _fsw(budget, SlowLaw(3, 0.002))
    for frame in _frames(12):
        fsw.on_sensor(frame)
    c = budget.counters
    assert c.cycles == 12 and c.slips == 12 and c.cycles_since_slip == 0
    slips = [e for e in budget.events if e.kind == "slip"]
    assert [e.cycle for e in slips] == [0, 5, 10]
    assert [e.suppressed for e in slips] == [0, 4, 4]
    assert c.max_ns >= 6_000_000


def test_hold_policy_discards_late_commands():
    budget = CycleBudget(budget_ns=1_000_000, overrun="hold")
    fsw = _fsw(budget, SlowLaw(3, 0.002))
    commands = [fsw.on_sensor(f) for f in _frames(3)]
    assert all(rec.event == "overrun_hold" for _, rec in commands)
    assert all(np.array_equal(cmd.u, [0.0]) for cmd, _ in commands)   # nothing good yet: zero
    assert budget.counters.degraded_cycles == 3
    assert "held last command" in budget.events[-1].detail


def test_anytime_policy_drops_terms_that_do_not_fit():
    # predicted: 1 ms base + 2 ms per term; budget 3.5 ms → 2 terms of 3
    budget = CycleBudget(budget_ns=3_500_000, overrun="anytime", base_ns=1_000_000,
                         per_term_ns=2_000_000)
    law = SlowLaw(3, 0.0)
    fsw = _fsw(budget, law)
    law.calls.clear()
    for frame in _frames(4):
        _, rec = fsw.on_sensor(frame)
        assert rec.terms_planned == 2
    assert law.calls == [2, 2, 2, 2]
    degraded = [e for e in budget.events if e.kind == "degraded"]
    assert len(degraded) == 4 and degraded[0].detail == "terms 2..2 dropped"


def test_anytime_always_keeps_t0():
    budget = CycleBudget(budget_ns=1_000, overrun="anytime", base_ns=5_000, per_term_ns=5_000)
    assert budget.plan_terms(5) == 1


@pytest.mark.parametrize("kwargs, key", [({"budget_ns": 0}, "budget_us"),
                                         ({"budget_ns": 10, "overrun": "panic"}, "overrun")])
def test_bad_budget_settings_are_named(kwargs, key):
    with pytest.raises(ConfigError, match=key):
        CycleBudget(**kwargs)


def test_one_spike_degrades_a_few_cycles_not_the_rest_of_the_run():
    budget = CycleBudget(budget_ns=100_000, overrun="anytime", base_ns=10_000, per_term_ns=20_000)
    assert budget.plan_terms(5) == 5
    budget.record(0, 5_000_000, 5, 5)            # a 5 ms preemption spike
    assert budget.inflation == 4.0 and budget.plan_terms(5) == 1
    plans = []
    for cycle in range(1, 60):
        planned = budget.plan_terms(5)
        plans.append(planned)
        budget.record(cycle, 50_000, planned, 5)
    # full series again once 1 + 3·0.9ⁿ ≤ 100/90, i.e. after n = 32 quiet cycles
    assert plans[-1] == 5 and plans.index(5) == 32

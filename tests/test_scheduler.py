"""The fixed-rate scheduler: divisor validation and execution order."""

import pytest

from fsw.errors import ConfigError
from fsw.executive.scheduler import RateGroup, Scheduler


def test_rates_become_divisors_of_the_base_tick():
    sched = Scheduler.from_rates(1000, {"control": 1000, "telemetry": 100, "modes": 10})
    assert sched.base_tick_ns == 1_000_000
    assert [g.divisor for g in sched.groups] == [1, 10, 100]
    assert sched.period_ns("telemetry") == 10_000_000


@pytest.mark.parametrize("base, rates, fragment", [
    (1000, {"control": 300}, "does not divide the base rate 1000 Hz"),
    (1000, {"control": 2000}, "does not divide"),
    (1000, {"control": 0}, "expected > 0"),
    (3, {"control": 1}, "not a whole number of nanoseconds"),
])
def test_rates_that_do_not_divide_are_rejected(base, rates, fragment):
    with pytest.raises(ConfigError, match=fragment):
        Scheduler.from_rates(base, rates)


def test_bad_divisors_and_duplicate_names_are_rejected():
    with pytest.raises(ConfigError, match="divisor"):
        Scheduler(1000, [RateGroup("a", 0)])
    with pytest.raises(ConfigError, match="duplicate"):
        Scheduler(1000, [RateGroup("a", 1), RateGroup("a", 2)])
    with pytest.raises(ConfigError, match="base tick"):
        Scheduler(0, [])


def test_execution_order_is_fixed_and_what_runs():
    sched = Scheduler.from_rates(100, {"control": 100, "telemetry": 50})
    ran = []
    sched.group("control").add("law", lambda t, ns: ran.append((t, "control", "law")))
    sched.group("control").add("actuate", lambda t, ns: ran.append((t, "control", "actuate")))
    sched.group("telemetry").add("publish", lambda t, ns: ran.append((t, "telemetry", "publish")))
    order = sched.execution_order()
    assert order == [(0, "control", "law"), (0, "control", "actuate"),
                     (0, "telemetry", "publish"), (1, "control", "law"), (1, "control", "actuate")]
    for _ in range(4):
        sched.run_tick()
    assert ran == sched.execution_order(ticks=4)


def test_a_task_added_after_ticks_ran_runs_from_the_next_tick():
    sched = Scheduler.from_rates(100, {"control": 100, "telemetry": 50})
    ran = []
    sched.group("control").add("law", lambda t, ns: ran.append((t, "law")))
    sched.run_tick()
    sched.group("telemetry").add("publish", lambda t, ns: ran.append((t, "publish")))
    for _ in range(3):
        sched.run_tick()
    assert ran == [(0, "law"), (1, "law"), (2, "law"), (2, "publish"), (3, "law")]


def test_a_long_hyperperiod_runs_the_same_order_without_a_plan():
    # divisors 4099 and 4093 (primes): a hyperperiod of ~16.8 M ticks, not listed per tick
    sched = Scheduler(1000, [RateGroup("a", 1), RateGroup("b", 4099), RateGroup("c", 4093)])
    ran = []
    for g in sched.groups:
        g.add(g.name, lambda t, ns, name=g.name: ran.append((t, name)))
    for _ in range(4100):
        sched.run_tick()
    assert sched._plan is None
    assert [r for r in ran if r[1] != "a"] == [(0, "b"), (0, "c"), (4093, "c"), (4099, "b")]
    assert len(ran) == 4100 + 4

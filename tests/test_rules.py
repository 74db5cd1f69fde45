"""The decision rules (fsw/executive/rules.py): what each decides, and that its compiled form (numba's
compilation of the same source, which the compiled tick and kernels call) gives the same answer
as the plain function (which the readable path calls) on random and edge inputs."""

from __future__ import annotations

import numpy as np
import pytest

from fsw.executive import modes, rules
from fsw.laws import rules as law_rules
from fsw.executive.budget import CycleBudget

INF, NAN = float("inf"), float("nan")


def _frame_args(rng):
    return (bool(rng.random() < 0.8), bool(rng.random() < 0.8), int(rng.integers(-5, 100)),
            int(rng.integers(-5, 100)), bool(rng.random() < 0.7))


def _mode_args(rng):
    return (int(rng.integers(4)), int(rng.integers(0, 200)), int(rng.integers(50, 150)),
            bool(rng.random() < 0.5), int(rng.integers(0, 6)), int(rng.integers(1, 4)))


def _plan_args(rng):
    budget, base = int(rng.integers(1, 10**6)), int(rng.integers(0, 10**5))
    per_term = int(rng.choice([0, rng.integers(1, 10**5)]))
    inflation = float(rng.choice([1.0, rng.uniform(1.0, 4.0)]))
    if rng.random() < 0.2:                          # exactly on a term's predicted cost
        budget = int(inflation * base + inflation * per_term * 3)
    return (int(rng.integers(1, 8)), budget, base, per_term, inflation, bool(rng.random() < 0.7))


def _grid_args(rng):
    dt, last = int(rng.choice([1_000_000, 20_000_000_000, 7])), int(rng.integers(1, 5000))
    tf = dt * last
    if rng.random() < 0.5:                          # a time-scheduled frame
        return int(rng.integers(-2 * dt, tf + 3 * dt)), 0.0, False, dt, last, tf
    kind = rng.random()
    if kind < 0.2:                                  # on a row or half-way between two
        s = (int(rng.integers(-2, last + 3)) + float(rng.choice([0.0, 0.5]))) * dt * 1e-9
    elif kind < 0.3:
        s = float(rng.choice([NAN, INF, -INF, 1e300, -1e300, 5e-324]))
    else:
        s = float(rng.uniform(-0.1, 1.1) * tf * 1e-9)
    return 0, s, True, dt, last, tf


def _origin_args(rng):
    dt, last = int(rng.integers(1, 10**9)), int(rng.integers(1, 5000))
    return int(rng.integers(0, dt * last + 1)), dt, last


#: every rule: its module and the draw of its arguments
CASES = {"frame_code": (rules, _frame_args), "mode_transition": (rules, _mode_args),
         "planned_terms": (rules, _plan_args), "grid_position": (rules, _grid_args),
         "t0_origin": (law_rules, _origin_args)}


@pytest.mark.parametrize("name", sorted(CASES))
def test_each_rule_compiled_is_the_plain_rule(name):
    module, draw = CASES[name]
    plain, compiled = getattr(module, name), getattr(module, f"{name}_native")
    rng = np.random.default_rng(sorted(CASES).index(name))
    for _ in range(3000):
        args = draw(rng)
        assert compiled(*args) == plain(*args), (name, args)


@pytest.mark.parametrize("module", [rules, law_rules])
def test_every_rule_has_its_compiled_form_and_a_case_here(module):
    names = {n for n, f in vars(module).items() if not n.startswith("_")
             and getattr(f, "__module__", None) == module.__name__ and not n.endswith("_native")}
    assert {f"{n}_native" for n in names} <= set(vars(module))
    assert names == {n for n, (m, _) in CASES.items() if m is module}, \
        "a rule without a case in tests/test_rules.py"


def test_the_frame_codes():
    usable, invalid, stale = rules.FRAME_USABLE, rules.FRAME_INVALID, rules.FRAME_STALE
    assert rules.frame_code(True, True, 10, 0, False) == usable
    assert rules.frame_code(False, True, 10, 0, False) == invalid
    assert rules.frame_code(True, False, 10, 0, False) == invalid
    assert rules.frame_code(True, True, 10, 10, True) == stale      # repeated
    assert rules.frame_code(True, True, 9, 10, True) == stale       # reordered
    assert rules.frame_code(True, True, 11, 10, True) == usable
    assert rules.frame_code(False, True, 9, 10, True) == invalid    # invalid wins over stale


@pytest.mark.parametrize("mode, t_ns, usable, streak, expected", [
    (rules.MODE_BOOT, 5, False, 0, (rules.MODE_BOOT, 0)),
    (rules.MODE_BOOT, 5, True, 0, (rules.MODE_ACTIVE, rules.REASON_FIRST_VALID)),
    (rules.MODE_ACTIVE, 5, False, 2, (rules.MODE_ACTIVE, 0)),
    (rules.MODE_ACTIVE, 5, False, 3, (rules.MODE_SAFE, rules.REASON_INVALID_STREAK)),
    (rules.MODE_SAFE, 5, False, 9, (rules.MODE_SAFE, 0)),
    (rules.MODE_SAFE, 5, True, 0, (rules.MODE_ACTIVE, rules.REASON_VALID_AGAIN)),
    (rules.MODE_ACTIVE, 100, True, 0, (rules.MODE_COMPLETE, rules.REASON_HORIZON)),
    (rules.MODE_SAFE, 100, True, 0, (rules.MODE_COMPLETE, rules.REASON_HORIZON)),
    (rules.MODE_COMPLETE, 100, True, 0, (rules.MODE_COMPLETE, 0)),   # stays: no reason
])
def test_the_mode_rules(mode, t_ns, usable, streak, expected):
    assert rules.mode_transition(mode, t_ns, 100, usable, streak, 3) == expected


def test_the_mode_manager_reports_the_rules_reasons():
    logic = modes.ModeManager(100, 2)
    logic.update(0, 0, True)
    logic.invalid_streak = 2
    logic.update(1, 10, False)
    logic.update(2, 100, True)
    assert [(c.old, c.new, c.reason) for c in logic.changes] == [
        ("boot", "active", "first valid frame"), ("active", "safe", "2 consecutive invalid frames"),
        ("safe", "complete", "end of horizon")]
    assert modes.MODES[rules.MODE_SAFE] == modes.SAFE


def test_the_plan_keeps_t0_and_fits_the_budget():
    # no calibration or another policy: every term
    assert rules.planned_terms(5, 100, 10, 0, 1.0, True) == 5
    assert rules.planned_terms(5, 100, 10, 50, 1.0, False) == 5
    # base 100 + 3 terms of 300 = 1000 ns fits a 1000 ns budget exactly: 4 terms
    assert rules.planned_terms(5, 1000, 100, 300, 1.0, True) == 4
    assert rules.planned_terms(5, 999, 100, 300, 1.0, True) == 3
    assert rules.planned_terms(5, 1000, 100, 300, 2.0, True) == 2        # inflated ×2
    assert rules.planned_terms(5, 50, 100, 300, 1.0, True) == 1          # T0 always
    budget = CycleBudget(1000, "anytime", base_ns=100, per_term_ns=300)
    assert budget.plan_terms(5) == 4


def test_the_grid_row_is_the_nearest_and_clamped():
    dt, last, tf = 10, 5, 50
    assert rules.grid_position(14, 0.0, False, dt, last, tf) == (1, 14)
    assert rules.grid_position(15, 0.0, False, dt, last, tf) == (2, 15)   # half up (integers)
    assert rules.grid_position(-7, 0.0, False, dt, last, tf) == (0, 0)
    assert rules.grid_position(99, 0.0, False, dt, last, tf) == (5, 50)
    assert rules.grid_position(0, 25e-9, True, dt, last, tf) == (2, 25)   # half to even
    assert rules.grid_position(0, 35e-9, True, dt, last, tf) == (4, 35)
    assert rules.grid_position(0, 1e300, True, dt, last, tf) == (5, 50)
    assert rules.grid_position(0, -INF, True, dt, last, tf) == (0, 0)
    assert rules.grid_position(0, NAN, True, dt, last, tf) == (0, 0)


def test_t0_is_carried_from_the_nearest_row_horizon_included():
    assert law_rules.t0_origin(0, 10, 5) == (0, 0)
    assert law_rules.t0_origin(14, 10, 5) == (1, 4)
    assert law_rules.t0_origin(16, 10, 5) == (2, -4)
    assert law_rules.t0_origin(50, 10, 5) == (5, 0)
    assert law_rules.t0_origin(49, 10, 5) == (5, -1)

"""Per-cycle compute budget: counters, throttled slip events, and the overrun policy's plan.

Counters (telemetry, like F Prime's ``RgCycleSlips``): cycles, slips (control-step time over the
budget), degraded cycles, max and last step time, cycles since the last slip, and a window of
recent step times. A slip raises a ``slip`` warning event, throttled: at most one every
``warn_every`` cycles, each carrying how many slips it stands for, so a storm of slips does not
flood the log.

Overrun policies (``overrun``):

* ``anytime``: evaluate the θ-D series as an anytime computation: before each step, plan the
  number of terms whose predicted time fits the budget (T0 alone is always allowed); the
  prediction is inflation·(base + (terms − 1)·per_term), from a boot-time calibration. A slip
  raises the inflation to measured/predicted (at most :data:`MAX_INFLATION`); every cycle without
  a slip decays it back toward 1 by :data:`INFLATION_DECAY`, so one preemption spike degrades a
  few dozen cycles, not the rest of the run.
* ``hold``: compute in full; when the step slipped, discard the late command and hold the last one.
* ``none``: compute in full and only count.

Every degraded cycle (fewer terms than configured, or a held command) is recorded with what was
dropped.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from fsw.errors import ConfigError
from fsw.executive.rules import planned_terms

OVERRUN_POLICIES = ("anytime", "hold", "none")
MAX_INFLATION = 4.0
INFLATION_DECAY = 0.9


@dataclass(frozen=True)
class BudgetEvent:
    """A budget event (telemetry). ``kind`` is ``slip`` or ``degraded``."""

    cycle: int
    kind: str
    step_ns: int
    detail: str
    suppressed: int = 0


@dataclass
class BudgetCounters:
    """Budget telemetry counters."""

    cycles: int = 0
    slips: int = 0
    degraded_cycles: int = 0
    max_ns: int = 0
    last_ns: int = 0
    cycles_since_slip: int = 0
    recent_ns: deque = field(default_factory=lambda: deque(maxlen=64))


class CycleBudget:
    """Budget bookkeeping for one flight-software instance.

    Parameters
    ----------
    budget_ns : int
        Control-step budget per cycle, nanoseconds (> 0).
    overrun : str
        One of :data:`OVERRUN_POLICIES`.
    warn_every : int
        Minimum number of cycles between two slip warning events.
    base_ns, per_term_ns : int
        Predicted cost of a T0-only step and of each further term (the ``anytime`` plan).
    """

    def __init__(self, budget_ns: int, overrun: str = "anytime", warn_every: int = 100,
                 base_ns: int = 0, per_term_ns: int = 0) -> None:
        if isinstance(budget_ns, bool) or not isinstance(budget_ns, int) or budget_ns <= 0:
            raise ConfigError(f"key 'budget_us': budget {budget_ns!r} ns, expected a positive integer")
        if overrun not in OVERRUN_POLICIES:
            raise ConfigError(f"key 'overrun': {overrun!r}, expected one of {list(OVERRUN_POLICIES)}")
        self.budget_ns = budget_ns
        self.overrun = overrun
        self.warn_every = max(1, int(warn_every))
        self.base_ns = int(base_ns)
        self.per_term_ns = int(per_term_ns)
        self.counters = BudgetCounters()
        self.events: list[BudgetEvent] = []
        self._last_warning_cycle: int | None = None
        self._suppressed = 0
        self.inflation = 1.0

    def plan_terms(self, n_terms: int) -> int:
        """Terms to evaluate this cycle (``anytime``: those that fit; otherwise all): the rule
        :func:`fsw.executive.rules.planned_terms`, which the compiled tick runs too."""
        return planned_terms(n_terms, self.budget_ns, self.base_ns, self.per_term_ns,
                             self.inflation, self.overrun == "anytime")

    def record(self, cycle: int, step_ns: int, terms_planned: int, terms_configured: int) -> bool:
        """Account for one cycle; returns True when the command must be held (``hold`` policy)."""
        c = self.counters
        step_ns = int(step_ns)
        c.cycles += 1
        c.last_ns = step_ns
        if step_ns > c.max_ns:
            c.max_ns = step_ns
        c.recent_ns.append(step_ns)
        slipped = step_ns > self.budget_ns
        hold = slipped and self.overrun == "hold"
        if slipped:
            c.slips += 1
            c.cycles_since_slip = 0
            self._warn(cycle, int(step_ns))
            if self.overrun == "anytime" and self.base_ns + self.per_term_ns > 0:
                predicted = self.base_ns + (terms_planned - 1) * self.per_term_ns
                ratio = step_ns / max(1, predicted)
                self.inflation = min(MAX_INFLATION, max(self.inflation, ratio))
        else:
            c.cycles_since_slip += 1
            if self.inflation != 1.0:               # (at 1 the decay leaves it 1)
                self.inflation = 1.0 + (self.inflation - 1.0) * INFLATION_DECAY
        if terms_planned < terms_configured or hold:
            c.degraded_cycles += 1
            dropped = (f"held last command (step {step_ns} ns > budget {self.budget_ns} ns)" if hold
                       else f"terms {terms_planned}..{terms_configured - 1} dropped")
            self.events.append(BudgetEvent(cycle, "degraded", int(step_ns), dropped))
        return hold

    def _warn(self, cycle: int, step_ns: int) -> None:
        last = self._last_warning_cycle
        if last is not None and cycle - last < self.warn_every:
            self._suppressed += 1
            return
        self.events.append(BudgetEvent(cycle, "slip", step_ns,
                                       f"step {step_ns} ns > budget {self.budget_ns} ns",
                                       suppressed=self._suppressed))
        self._last_warning_cycle = cycle
        self._suppressed = 0

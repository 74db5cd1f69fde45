"""A fixed-rate scheduler on an integer-nanosecond clock: a base tick and rate groups.

Like F Prime's rate groups: one base tick of ``base_tick_ns``; each rate group runs every
``divisor`` ticks (its period is ``divisor · base_tick_ns``), at tick offsets 0, divisor, 2·divisor…
Groups run in their declared order within a tick, and tasks in their declared order within a
group; :meth:`Scheduler.execution_order` lists that order for inspection. The groups are fixed
when the scheduler is built; tasks are added with :meth:`RateGroup.add` (the only supported
change: the tasks due on each tick are listed once, and again after an add). A task added while
a tick runs runs from the next tick on.

Rates that do not divide the base rate are rejected with a clear error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Callable

from fsw.errors import ConfigError

NS_PER_S = 1_000_000_000
#: the longest hyperperiod (in base ticks) whose per-tick task lists are precomputed
MAX_PLAN_TICKS = 4096

Task = Callable[[int, int], None]   # task(tick, t_ns)


@dataclass
class RateGroup:
    """Tasks that run together every ``divisor`` base ticks.

    Attributes
    ----------
    name : str
    divisor : int
        Runs on ticks where ``tick % divisor == 0`` (≥ 1).
    tasks : list of (name, callable)
        Each callable is called as ``task(tick, t_ns)``.
    """

    name: str
    divisor: int
    tasks: list[tuple[str, Task]] = field(default_factory=list)
    #: called when a task is added (the scheduler forgets its per-tick plan)
    on_change: Callable[[], None] | None = field(default=None, repr=False, compare=False)

    def add(self, name: str, task: Task) -> "RateGroup":
        """Append a task; returns the group (for chaining)."""
        self.tasks.append((name, task))
        if self.on_change is not None:
            self.on_change()
        return self


class Scheduler:
    """Runs rate groups off one base tick.

    Parameters
    ----------
    base_tick_ns : int
        Base tick period, integer nanoseconds (> 0).
    groups : list of RateGroup
        In execution order. Names must be unique; divisors integers ≥ 1.
    """

    def __init__(self, base_tick_ns: int, groups: list[RateGroup]) -> None:
        if isinstance(base_tick_ns, bool) or not isinstance(base_tick_ns, int) or base_tick_ns <= 0:
            raise ConfigError(f"scheduler: base tick {base_tick_ns!r} ns, expected a positive integer")
        names = [g.name for g in groups]
        if len(set(names)) != len(names):
            raise ConfigError(f"scheduler: duplicate rate-group names in {names}")
        for g in groups:
            if isinstance(g.divisor, bool) or not isinstance(g.divisor, int) or g.divisor < 1:
                raise ConfigError(f"scheduler: rate group '{g.name}' divisor {g.divisor!r}, "
                                  f"expected an integer >= 1")
        self.base_tick_ns = base_tick_ns
        self.groups = tuple(groups)
        self.tick = 0
        self._plan: tuple[tuple[Task, ...], ...] | None = None   # tasks due per tick, one cycle
        self._planned = False
        #: how many times the tasks have changed (an add): a caller that runs the tasks' work
        #: itself checks it is still theirs
        self.revision = 0
        for g in self.groups:
            g.on_change = self._forget_plan

    def _forget_plan(self) -> None:
        self._planned = False
        self.revision += 1

    def _due(self) -> tuple[tuple[Task, ...], ...] | None:
        """The tasks due on each tick of one hyperperiod, in order (None when the hyperperiod
        is over :data:`MAX_PLAN_TICKS` ticks)."""
        ticks = math.lcm(*(g.divisor for g in self.groups)) if self.groups else 1
        if ticks > MAX_PLAN_TICKS:
            return None
        return tuple(tuple(task for g in self.groups if t % g.divisor == 0
                           for _, task in g.tasks) for t in range(ticks))

    @classmethod
    def from_rates(cls, base_rate_hz: float, rates_hz: dict[str, float]) -> "Scheduler":
        """Scheduler with empty groups at the given rates (declared order kept).

        Raises
        ------
        ConfigError
            When the base period is not a whole number of nanoseconds, or a rate does not
            divide the base rate (naming the rate and the base).
        """
        base = Fraction(str(base_rate_hz))
        if base <= 0:
            raise ConfigError(f"scheduler: base rate {base_rate_hz!r} Hz, expected > 0")
        tick = Fraction(NS_PER_S) / base
        if tick.denominator != 1:
            raise ConfigError(f"scheduler: base rate {base_rate_hz} Hz has a period of {float(tick)} "
                              f"ns, not a whole number of nanoseconds")
        return cls.from_tick(int(tick), rates_hz)

    @classmethod
    def from_tick(cls, base_tick_ns: int, rates_hz: dict[str, float | None]) -> "Scheduler":
        """Scheduler on a base tick of ``base_tick_ns`` with groups at ``rates_hz`` (None: the
        base rate). Each rate must divide the base rate 10⁹/base_tick_ns exactly."""
        if isinstance(base_tick_ns, bool) or not isinstance(base_tick_ns, int) or base_tick_ns <= 0:
            raise ConfigError(f"scheduler: base tick {base_tick_ns!r} ns, expected a positive integer")
        base = Fraction(NS_PER_S, base_tick_ns)
        groups = []
        for name, rate in rates_hz.items():
            if rate is None:
                groups.append(RateGroup(name, 1))
                continue
            r = Fraction(str(rate))
            if r <= 0:
                raise ConfigError(f"scheduler: rate group '{name}' rate {rate!r} Hz, expected > 0")
            div = base / r
            if div.denominator != 1:
                raise ConfigError(f"scheduler: rate group '{name}' at {rate} Hz does not divide the "
                                  f"base rate {float(base):g} Hz (ratio {float(div):.6g})")
            groups.append(RateGroup(name, int(div)))
        return cls(base_tick_ns, groups)

    def advance(self) -> int:
        """Move to the next tick without running the current one's tasks (their owner ran
        their work itself: the executive's compiled tick); returns the tick passed."""
        t = self.tick
        self.tick = t + 1
        return t

    def group(self, name: str) -> RateGroup:
        """The rate group called ``name``."""
        for g in self.groups:
            if g.name == name:
                return g
        raise KeyError(name)

    def period_ns(self, name: str) -> int:
        """Period of a rate group, nanoseconds."""
        return self.group(name).divisor * self.base_tick_ns

    def execution_order(self, ticks: int | None = None) -> list[tuple[int, str, str]]:
        """(tick, group, task) in the order they run, over one hyperperiod (or ``ticks`` ticks)."""
        if ticks is None:
            ticks = math.lcm(*(g.divisor for g in self.groups)) if self.groups else 1
        return [(t, g.name, name) for t in range(ticks) for g in self.groups
                if t % g.divisor == 0 for name, _ in g.tasks]

    def run_tick(self) -> int:
        """Run every group due on the current tick, in order; advance the tick. Returns the tick run.

        The tasks due on each tick of the hyperperiod are listed once (again after a task is
        added); a hyperperiod over :data:`MAX_PLAN_TICKS` ticks is walked group by group."""
        t = self.tick
        t_ns = t * self.base_tick_ns
        if not self._planned:
            self._plan, self._planned = self._due(), True
        plan = self._plan
        if plan is not None:
            for task in plan[t % len(plan)]:
                task(t, t_ns)
        else:
            for g in self.groups:
                if t % g.divisor == 0:
                    for _, task in g.tasks:
                        task(t, t_ns)
        self.tick = t + 1
        return t


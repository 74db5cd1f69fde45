"""A scenario resolved once into the plan of a run: its clock, the law's settings, the cost
weights, the vehicles, the flight software's command limit.

:func:`plan_of` is called once at a run's entry (the engine's :func:`sim.engine.run.execute`,
the HIL run and flight process, the batched studies, ``thetad verify``); everything after it
reads the plan's fields, not the scenario's keys. Each derived value is computed, and its keys
checked, in exactly one function: the clock's here (:func:`_period_ns`, :func:`_cycles`,
:func:`_truth_substeps`, :func:`_rate_or_every_tick`), the law's, the weights' and the limits'
in :mod:`config.assembly`.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from config.scenario import Scenario
from fsw.errors import ConfigError
from fsw.estimation.base import NavigationSettings
from fsw.laws.thetad import ThetaDSettings
from fsw.weights import Weights


@dataclass(frozen=True)
class Clock:
    """A run's time, integer nanoseconds throughout.

    Attributes
    ----------
    period_ns : int
        The flight cycle period (the executive's base tick), ns.
    cycles : int
        Cycles to run at most (a truth may end the run before: a touchdown).
    truth_substeps : int
        RK4 steps of the truth per flight cycle.
    budget_ns : int
        The control step's budget per cycle, ns.
    telemetry_rate_hz, mode_rate_hz : float or None
        The executive's telemetry and mode rate groups (None: every tick).
    """

    period_ns: int
    cycles: int
    truth_substeps: int
    budget_ns: int
    telemetry_rate_hz: float | None
    mode_rate_hz: float | None

    @property
    def period_s(self) -> float:
        """The flight cycle period, s."""
        return self.period_ns / 1e9


@dataclass(frozen=True)
class VehiclePlan:
    """One vehicle of a run: its name (None for the one vehicle of a plant scenario), its
    initial state (None: the truth's own, e.g. ``x0 = "measured"``) and whether the flight
    software commands it."""

    name: str | None
    x0: np.ndarray | None
    controlled: bool


@dataclass(frozen=True)
class RunPlan:
    """What a run is made of, resolved from its scenario once (:func:`plan_of`).

    Attributes
    ----------
    scenario : Scenario
        The scenario it was resolved from (its plant, its source, its keys for the log).
    clock : Clock
    settings : ThetaDSettings
        The online law's settings.
    weights : Weights
        Q, R, S_f, checked.
    vehicles : tuple of VehiclePlan
        The one vehicle, or a formation's leader and followers, in order.
    measured_size : int
        Length of the measured vector a sensor frame carries.
    command_limit : (m,) array or None
        The saturation the flight software applies to its own command (None: none).
    navigation : NavigationSettings or None
        The estimator's settings (None: ``estimator = "none"``, the law flies on the frame).
    """

    scenario: Scenario
    clock: Clock
    settings: ThetaDSettings
    weights: Weights
    vehicles: tuple[VehiclePlan, ...]
    measured_size: int
    command_limit: np.ndarray | None
    navigation: NavigationSettings | None = None

    @property
    def plant(self):
        """The scenario's plant (the flight model)."""
        return self.scenario.plant

    @property
    def cfg(self):
        """The scenario's typed keys (what has no field of its own here)."""
        return self.scenario.cfg


def plan_of(scenario: Scenario) -> RunPlan:
    """The plan of a run of ``scenario``: every derived value computed and checked once.

    Raises
    ------
    ConfigError
        A key, or a combination of keys, that no run can be made of (named).
    """
    from config.assembly import (command_limit_of, measured_size, navigation_of, settings_of,
                                 vehicle_plan, weights_of)

    period_ns = _period_ns(scenario)
    clock = Clock(period_ns=period_ns, cycles=_cycles(scenario, period_ns),
                  truth_substeps=_truth_substeps(scenario, period_ns),
                  budget_ns=scenario.budget_ns_for(period_ns),
                  telemetry_rate_hz=_rate_or_every_tick(scenario, "telemetry_rate"),
                  mode_rate_hz=_rate_or_every_tick(scenario, "mode_rate"))
    return RunPlan(scenario=scenario, clock=clock, settings=settings_of(scenario),
                   weights=weights_of(scenario), vehicles=tuple(vehicle_plan(scenario)),
                   measured_size=measured_size(scenario),
                   command_limit=command_limit_of(scenario), navigation=navigation_of(scenario))


def _period_ns(scenario: Scenario) -> int:
    """The flight cycle period, integer ns: 1/``rate``, or the table's dt for time-scheduled
    plants without a rate (then the two must agree)."""
    rate = scenario.cfg.rate
    time_scheduled = scenario.plant.schedule[0] == "t"
    if rate == 0:
        if not time_scheduled:
            raise ConfigError(f"key 'rate': the plant '{scenario.plant.name}' is scheduled on "
                              f"{scenario.plant.schedule[0]}; give the flight rate (--rate HZ)")
        return scenario.dt_ns
    period = Fraction(10**9) / Fraction(str(rate))
    if period.denominator != 1:
        raise ConfigError(f"key 'rate': {rate} Hz has a period of {float(period)} ns, not a whole "
                          f"number of nanoseconds")
    if time_scheduled and int(period) != scenario.dt_ns:
        raise ConfigError(f"key 'rate': {rate} Hz does not match dt = {scenario.cfg.dt} s of the "
                          f"time-scheduled gain table")
    return int(period)


def _cycles(scenario: Scenario, period_ns: int) -> int:
    """Cycles to run at most: tf/dt for time-scheduled plants, else ``t_max``/period."""
    if scenario.plant.schedule[0] == "t":
        return scenario.tf_ns // period_ns
    if scenario.cfg.t_max == 0:
        raise ConfigError(f"key 't_max': the plant '{scenario.plant.name}' is scheduled on "
                          f"{scenario.plant.schedule[0]}; give the longest run time in seconds")
    return int(np.ceil(scenario.cfg.t_max * 1e9 / period_ns))


def _truth_substeps(scenario: Scenario, period_ns: int) -> int:
    """RK4 steps of the truth per flight cycle: ``truth_rate`` / flight rate when a truth rate
    is given (it must be an integer multiple of the flight rate), else ``truth_substeps``."""
    rate = scenario.cfg.truth_rate
    if rate == 0:
        return int(scenario.cfg.truth_substeps)
    ratio = Fraction(str(rate)) * Fraction(period_ns, 10**9)
    if ratio.denominator != 1 or ratio < 1:
        raise ConfigError(f"key 'truth_rate': {rate} Hz is not an integer multiple of the flight "
                          f"rate {1e9 / period_ns:g} Hz")
    return int(ratio)


def _rate_or_every_tick(scenario: Scenario, key: str) -> float | None:
    """A rate group's key in Hz, None for 0 (every tick)."""
    value = getattr(scenario.cfg, key)
    return None if value == 0 else float(value)

"""A scenario resolved once into the plan of a run: its clock, the law's settings, the cost
weights, the vehicles, the flight software's command limit, the estimator's settings and the
gain table's design.

:func:`plan_of` is called once at a run's entry (the engine's :func:`sim.engine.run.execute`,
the HIL run and flight process, the batched studies, ``thetad verify``); everything after it
reads the plan's fields, not the scenario's keys. Each scenario key is read and checked in
exactly one function of this module (the formation's in :func:`config.consensus.formation_of`);
the builders of the flight side (:mod:`config.assembly`) read the plan only.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from typing import TYPE_CHECKING
from pathlib import Path

import numpy as np

from config.consensus import LEADER, FormationPlan, formation_of
from config.scenario import Scenario
from fsw.analysis.d_terms_auto import AutoChoice, Limits
from fsw.errors import ConfigError
from fsw.estimation.base import NavigationSettings
from fsw.gains.spec import DesignSpec
from fsw.laws.thetad import ThetaDSettings
from fsw.plant import FrameModel, ScheduleRate, is_builtin_plant
from fsw.weights import Weights, matrix_from_config

if TYPE_CHECKING:
    from fsw.analysis.certificate import Certificate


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
    design : DesignSpec
        The gain table's design, completed about the initial state when it is known.
    auto_d : AutoChoice or None
        What the automatic D terms predict with (``d_terms = "auto"``), else None.
    formation : FormationPlan or None
        A formation's followers and graph (``kind = "consensus"``), else None.
    plant_file : dict
        A user plant's file and SHA-256 (``plant_file``, ``plant_sha256``); empty for thetad's
        built-in plants.
    certificate : Certificate or None
        The convergence certificate the flight software checks its guard trips against (key
        ``certificate``, read when the plan is made), else None.
    basis : RunPlan or None
        The plan of the scenario whose table this run flies when it is not its own (a campaign
        case flies its nominal's, :attr:`Scenario.nominal`); None: its own.
    """

    scenario: Scenario
    clock: Clock
    settings: ThetaDSettings
    weights: Weights
    vehicles: tuple[VehiclePlan, ...]
    measured_size: int
    command_limit: np.ndarray | None
    design: DesignSpec
    navigation: NavigationSettings | None = None
    auto_d: AutoChoice | None = None
    formation: FormationPlan | None = None
    plant_file: dict | None = None
    certificate: "Certificate | None" = None
    basis: "RunPlan | None" = None

    @property
    def plant(self):
        """The scenario's plant (the flight model)."""
        return self.scenario.plant

    @property
    def cfg(self):
        """The scenario's typed keys (what has no field of its own here)."""
        return self.scenario.cfg

    @property
    def table_basis(self) -> "RunPlan":
        """The plan whose design the flown table must be (:attr:`basis`, else this one)."""
        return self.basis or self


def plan_of(scenario: Scenario) -> RunPlan:
    """The plan of a run of ``scenario``: every derived value computed and checked once.

    Raises
    ------
    ConfigError
        A key, or a combination of keys, that no run can be made of (named).
    """
    period_ns = _period_ns(scenario)
    clock = Clock(period_ns=period_ns, cycles=_cycles(scenario, period_ns),
                  truth_substeps=_truth_substeps(scenario, period_ns),
                  budget_ns=_budget_ns(scenario, period_ns),
                  telemetry_rate_hz=_rate_or_every_tick(scenario, "telemetry_rate"),
                  mode_rate_hz=_rate_or_every_tick(scenario, "mode_rate"))
    formation = formation_of(scenario) if scenario.cfg.kind == "consensus" else None
    settings, weights = settings_of(scenario), weights_of(scenario)
    return RunPlan(scenario=scenario, clock=clock, settings=settings, weights=weights,
                   vehicles=tuple(_vehicles(scenario, formation)),
                   measured_size=measured_size(scenario),
                   command_limit=command_limit_of(scenario),
                   design=design_spec_of(scenario, weights),
                   navigation=navigation_of(scenario, clock),
                   auto_d=auto_choice_of(scenario, settings), formation=formation,
                   plant_file=plant_file_record(scenario), certificate=certificate_of(scenario),
                   basis=None if scenario.nominal is None else plan_of(scenario.nominal))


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


def certificate_of(scenario: Scenario) -> "Certificate | None":
    """The convergence certificate named by the key ``certificate`` (read and checked), or
    None."""
    if not scenario.cfg.certificate:
        return None
    from fsw.analysis.certificate import Certificate

    return Certificate.load(scenario.cfg.certificate)


def _budget_ns(scenario: Scenario, period_ns: int) -> int:
    """The control step's budget per cycle, integer ns (``budget_us``; 0 means the period)."""
    us = scenario.cfg.budget_us
    return period_ns if us == 0 else max(1, int(round(us * 1000)))


def weights_of(scenario: Scenario) -> Weights:
    """The validated cost weights of a scenario."""
    p = scenario.plant
    return Weights.from_config(scenario.cfg.Q, scenario.cfg.R, scenario.cfg.S_f, p.n, p.m)


def settings_of(scenario: Scenario) -> ThetaDSettings:
    """Online θ-D settings of a scenario."""
    return ThetaDSettings(n_terms=scenario.cfg.n_terms, theta=float(scenario.cfg.theta),
                          guard=scenario.cfg.guard, kernel=scenario.cfg.kernel,
                          guard_measure=scenario.cfg.guard_measure, unusable=scenario.cfg.unusable,
                          time_to_go=scenario.cfg.time_to_go,
                          discrete_freeze=scenario.cfg.discrete_freeze,
                          sdc_kernel=scenario.cfg.sdc_kernel)


def design_spec_of(scenario: Scenario, weights: Weights) -> DesignSpec:
    """The gain table's design as the scenario's keys give it (the split per ``split``, the
    factorization checked to ``factorization_tol`` before a design)."""
    cfg = scenario.cfg
    return DesignSpec(plant=scenario.plant, weights=weights, dt_ns=scenario.dt_ns,
                      tf_ns=scenario.tf_ns, n_terms=cfg.n_terms, d_terms=cfg.d_terms,
                      d_k=cfg.d_k, d_l=float(cfg.d_l), cond_max=float(cfg.cond_max),
                      kappa_max=float(cfg.kappa_max), ill_conditioned=cfg.ill_conditioned,
                      form=form_of(scenario), split=cfg.split,
                      factorization_tol=float(cfg.factorization_tol), x0=scenario.x0)


def form_of(scenario: Scenario) -> str:
    """The gain table's form: "discrete" (``discrete = true``: sampled at the grid step, the
    flight period for time-scheduled plants, the row step in X for the RLV) or "continuous"."""
    return "discrete" if scenario.cfg.discrete else "continuous"


def auto_choice_of(scenario: Scenario, settings: ThetaDSettings) -> AutoChoice | None:
    """What the automatic D terms predict with (``d_terms = "auto"``), else None.

    Raises
    ------
    ConfigError
        ``"auto"`` for a run that is not one vehicle's θ-D closed loop.
    """
    cfg = scenario.cfg
    if cfg.d_terms != "auto":
        return None
    if cfg.kind != "single" or cfg.controller != "thetad":
        raise ConfigError(f"key 'd_terms': \"auto\" predicts one vehicle's θ-D closed loop "
                          f"(kind {cfg.kind!r}, controller {cfg.controller!r} "
                          f"given); set d_terms = true or false")
    return AutoChoice(settings, limits_of(scenario), dict(cfg.x0_envelope))


def limits_of(scenario: Scenario) -> Limits:
    """The actuator's limits as the flight side knows them (``actuator.saturation`` and
    ``actuator.rate_limit``, per control), for the law's own limit and the D-term design."""
    m = scenario.plant.m

    def per_control(key: str) -> np.ndarray | None:
        value = scenario.cfg.actuator.get(key)
        if value is None:
            return None
        try:
            arr = np.asarray(value, dtype=float)
            arr = np.broadcast_to(arr, (m,)).copy() if arr.ndim <= 1 else None
        except (TypeError, ValueError):
            arr = None
        if arr is None or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
            raise ConfigError(f"key 'actuator.{key}': expected a positive number or {m} "
                              f"positive numbers (one per control), got {value!r}")
        return arr

    return Limits(per_control("saturation"), per_control("rate_limit"))


def command_limit_of(scenario: Scenario) -> np.ndarray | None:
    """The saturation the flight software applies to its own command (``input_limit =
    "saturate"``), or None (the law does not limit; the actuator still does)."""
    if scenario.cfg.input_limit == "none":
        return None
    saturation = limits_of(scenario).saturation
    if saturation is None:
        raise ConfigError("key 'input_limit': \"saturate\" needs actuator.saturation")
    return saturation


def measured_size(scenario: Scenario) -> int:
    """Length of the measured vector the flight software receives."""
    return scenario.plant.measurement_size or scenario.plant.n


def _vehicles(scenario: Scenario, formation: FormationPlan | None) -> list[VehiclePlan]:
    """The vehicles of a run, in order: the one vehicle, or a formation's leader
    (uncontrolled) and its followers."""
    if formation is None:
        return [VehiclePlan(None, scenario.x0, True)]
    return [VehiclePlan(LEADER, scenario.x0, False)] + [
        VehiclePlan(name, x, True) for name, x in zip(formation.names, formation.states)]


#: the ``navigation`` table's keys
NAVIGATION_KEYS = ("x0", "P0", "W", "V", "substeps", "h", "n_terms", "guard", "measured",
                   "disturbance", "delay_cycles")
#: the keys only the θ-D filter reads
THETAD_FILTER_KEYS = ("h", "n_terms", "guard")


def navigation_of(scenario: Scenario, clock: Clock) -> NavigationSettings | None:
    """The estimator's settings (the ``navigation`` table), or None when ``estimator`` is
    ``none``. Defaults: ``x0`` the scenario's (with ``x0 = "measured"``: the first usable
    frame's measured states, zero for the others); every state measured (``measured``: the state
    names the estimator reads from the frame, H their rows of I); ``V`` the sensor's declared
    noise squared on the measured states (``sensor.noise_std``); ``P0`` that noise squared on
    every state (V when the sensor declares none and every state is measured); ``W`` = P0's
    default / tf (over the whole horizon the process noise adds one
    measurement variance); 4 RK4 substeps a cycle.

    Raises
    ------
    ConfigError
        An unknown entry, a matrix of the wrong shape or not symmetric positive (semi)definite,
        no V where the sensor declares no noise, or a plant or run kind the estimators do not
        take yet (named).
    """
    cfg, plant = scenario.cfg, scenario.plant
    if cfg.estimator == "none":
        return None
    nav = dict(cfg.navigation)
    framed = _estimable(scenario, nav)         # a frame model: its prepared state is read
    n = plant.n
    x0 = scenario.x0 if "x0" not in nav else _finite_vector(nav["x0"], n, "navigation.x0",
                                                            plant.state_names)
    measured = _measured_of(nav, plant)
    if x0 is None and measured is not None and "P0" not in nav:
        raise ConfigError("key 'navigation.P0': with no x0 (x0 = \"measured\") the states not "
                          "measured start at 0; give their covariance P0 (or navigation.x0)")
    V, P0, W = _covariances(scenario, nav, measured, framed)
    rows = slice(None) if measured is None else list(measured)
    x0, H = None if x0 is None else np.array(x0, dtype=float), np.eye(n)[rows]
    extra = {}
    if "disturbance" in nav:                  # the inputs' disturbance as more states
        d_p0, d_w, feedforward = _disturbance_of(nav["disturbance"], plant.m)
        m = plant.m
        x0 = None if x0 is None else np.concatenate([x0, np.zeros(m)])
        P0, W = _block_diag(P0, d_p0), _block_diag(W, d_w)
        H = np.hstack([H, np.zeros((H.shape[0], m))])
        extra = {"disturbance": m, "feedforward": feedforward,
                 "measured": tuple(range(n)) if measured is None else measured}
    return NavigationSettings(**{
        "x0": x0, "P0": P0, "W": W, "V": V, "H": H, "measured": measured,
        **_filter_options(nav), "h": _nominal_interval(scenario, nav, clock),
        "rows": clock.cycles + 1, "kernel": cfg.kernel, **extra,
        "delay_cycles": _delay_of(scenario, nav, framed), "period_s": clock.period_s})


def _delay_of(scenario: Scenario, nav: dict, framed: bool) -> int:
    """``navigation.delay_cycles`` (default: the sensor's ``delay_cycles``), checked."""
    delay = nav.get("delay_cycles", scenario.cfg.sensor.get("delay_cycles", 0))
    if isinstance(delay, bool) or not isinstance(delay, int) or not 0 <= delay <= 100:
        raise ConfigError(f"key 'navigation.delay_cycles': expected an integer 0 ... 100, got "
                          f"{delay!r}")
    if delay and framed:
        raise ConfigError(f"key 'navigation.delay_cycles': {delay}: the plant "
                          f"'{scenario.plant.name}' prepares its state from the frame (its "
                          f"context is the frame's); a delayed frame's compensation is not "
                          f"built for it: set navigation.delay_cycles = 0")
    return delay


def _estimable(scenario: Scenario, nav: dict) -> bool:
    """Refuse a navigation table or a run the estimators do not take (named); whether the
    plant is a frame model (the estimator reads its prepared state)."""
    cfg, plant = scenario.cfg, scenario.plant
    unknown = sorted(set(nav) - set(NAVIGATION_KEYS))
    if unknown:
        raise ConfigError(f"key 'navigation': unknown entries {unknown}; known: "
                          f"{list(NAVIGATION_KEYS)}")
    if cfg.kind != "single":
        raise ConfigError(f"key 'estimator': {cfg.estimator!r} flies one vehicle (not kind "
                          f"{cfg.kind!r}, yet)")
    unread = sorted(set(nav) & set(THETAD_FILTER_KEYS)) if cfg.estimator != "thetad" else []
    if unread:
        raise ConfigError(f"key 'navigation.{unread[0]}': only the θ-D filter reads it "
                          f"(estimator = {cfg.estimator!r})")
    framed = isinstance(plant, FrameModel)
    if not framed and measured_size(scenario) != plant.n:
        raise ConfigError(f"key 'estimator': the frame carries {measured_size(scenario)} values "
                          f"for {plant.n} states, and the plant '{plant.name}' does not prepare "
                          f"its state from it; its estimator is not taken yet")
    if framed and "V" not in nav:
        raise ConfigError(f"key 'navigation.V': the plant '{plant.name}' prepares its "
                          f"flight-model state from the frame, whose noise the sensor's does not "
                          f"give; give the measurement noise covariance V of the measured states")
    return framed


def _covariances(scenario: Scenario, nav: dict, measured: tuple[int, ...] | None,
                 framed: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(V, P0, W) of the navigation table, each given or defaulted (:func:`navigation_of`) and
    checked."""
    cfg, plant = scenario.cfg, scenario.plant
    n = plant.n
    p = n if measured is None else len(measured)
    rows = slice(None) if measured is None else list(measured)
    needs_std = "V" not in nav or (measured is not None and not {"P0", "W"} <= set(nav))
    if framed or not needs_std:
        std = np.zeros(n)                      # the sensor's noise is not needed
    else:
        std = _finite_vector(cfg.sensor.get("noise_std", 0.0), n, "sensor.noise_std",
                             plant.state_names, broadcast=True)
    if "V" in nav:
        V = matrix_from_config(nav["V"], p, "navigation.V")
    elif np.all(std[rows] > 0):
        V = np.diag(std[rows] ** 2)
    else:
        raise ConfigError("key 'navigation.V': the sensor declares no noise on every measured "
                          "state (sensor.noise_std); give the measurement noise covariance V")
    if measured is None:
        every = V                              # every state measured: P0 = V, W = V / tf
    elif np.all(std > 0):
        every = np.diag(std ** 2)              # the sensor's noise on every state
    else:
        every = None
    for key in ("P0", "W"):
        if key not in nav and every is None:
            raise ConfigError(f"key 'navigation.{key}': with a partial measurement its default "
                              f"is the sensor's noise on every state, which is not declared"
                              f"{' (a frame model prepares its state)' if framed else ''}; "
                              f"give {key}")
    P0 = matrix_from_config(nav["P0"], n, "navigation.P0") if "P0" in nav else every.copy()
    W = (matrix_from_config(nav["W"], n, "navigation.W") if "W" in nav
         else every / float(cfg.tf))
    for name, value, definite in (("V", V, True), ("P0", P0, True), ("W", W, False)):
        check_covariance(value, f"navigation.{name}", definite)
    return V, P0, W


def _filter_options(nav: dict) -> dict:
    """``substeps`` (EKF), ``n_terms`` and ``guard`` (θ-D filter), checked."""
    substeps = nav.get("substeps", 4)
    if isinstance(substeps, bool) or not isinstance(substeps, int) or not 1 <= substeps <= 1000:
        raise ConfigError(f"key 'navigation.substeps': expected an integer 1 ... 1000, got "
                          f"{substeps!r}")
    n_terms = nav.get("n_terms", 3)
    if isinstance(n_terms, bool) or not isinstance(n_terms, int) or not 1 <= n_terms <= 10:
        raise ConfigError(f"key 'navigation.n_terms': expected an integer 1 ... 10, got "
                          f"{n_terms!r}")
    guard = nav.get("guard", "truncate")
    if guard not in ("truncate", "off"):
        raise ConfigError(f"key 'navigation.guard': expected \"truncate\" or \"off\", got "
                          f"{guard!r}")
    return {"substeps": substeps, "n_terms": n_terms, "guard": guard}


#: the ``navigation.disturbance`` table's keys
DISTURBANCE_KEYS = ("P0", "W", "feedforward")


def _disturbance_of(table, m: int) -> tuple[np.ndarray, np.ndarray, bool]:
    """(P0, W, feedforward) of the input-disturbance states (``navigation.disturbance``): P0
    their prior covariance (control units squared; required), W their random walk's intensity
    (per unit of the independent variable; default 0: a constant), ``feedforward`` whether the
    flight software subtracts the estimate from its command (default true)."""
    if not isinstance(table, dict):
        raise ConfigError(f"key 'navigation.disturbance': expected a table with "
                          f"{list(DISTURBANCE_KEYS)}, got {table!r}")
    unknown = sorted(set(table) - set(DISTURBANCE_KEYS))
    if unknown:
        raise ConfigError(f"key 'navigation.disturbance': unknown entries {unknown}; known: "
                          f"{list(DISTURBANCE_KEYS)}")
    if "P0" not in table:
        raise ConfigError("key 'navigation.disturbance.P0' is required: the prior covariance of "
                          "the disturbance, control units squared")
    p0 = matrix_from_config(table["P0"], m, "navigation.disturbance.P0")
    w = matrix_from_config(table.get("W", 0.0), m, "navigation.disturbance.W")
    check_covariance(p0, "navigation.disturbance.P0", True)
    check_covariance(w, "navigation.disturbance.W", False)
    feedforward = table.get("feedforward", True)
    if not isinstance(feedforward, bool):
        raise ConfigError(f"key 'navigation.disturbance.feedforward': expected true or false, "
                          f"got {feedforward!r}")
    return p0, w, feedforward


def _block_diag(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros((a.shape[0] + b.shape[0],) * 2)
    out[:a.shape[0], :a.shape[0]], out[a.shape[0]:, a.shape[0]:] = a, b
    return out


def _finite_vector(value, n: int, key: str, names, broadcast: bool = False) -> np.ndarray:
    """``n`` finite numbers from a config value (``broadcast``: a scalar too), or a
    ConfigError naming ``key``."""
    try:
        arr = np.asarray(value, dtype=float)
        if broadcast:
            arr = np.broadcast_to(arr, (n,))
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ConfigError(f"key '{key}': expected {n} finite numbers ({', '.join(names)}), got "
                          f"{value!r}")
    return np.array(arr, dtype=float)


def _measured_of(nav: dict, plant) -> tuple[int, ...] | None:
    """The states the estimator reads from the frame (``navigation.measured``: state names, in
    the plant's order, or ``"declared"``: the plant's own :attr:`~fsw.plant.Plant.
    measured_states`, what such a vehicle's sensors realistically measure), None for every
    state."""
    if "measured" not in nav:
        return None
    names = nav["measured"]
    if names == "declared":
        names = list(getattr(plant, "measured_states", None) or ())
        if not names:
            raise ConfigError(f"key 'navigation.measured': \"declared\", but the plant "
                              f"'{plant.name}' declares no measured_states; name the states")
    known = list(plant.state_names)
    if (not isinstance(names, list) or not names or len(set(names)) != len(names)
            or any(name not in known for name in names)):
        raise ConfigError(f"key 'navigation.measured': expected \"declared\" or distinct "
                          f"state names of {known}, got {names!r}")
    return tuple(sorted(known.index(name) for name in names))


def _nominal_interval(scenario: Scenario, nav: dict, clock: Clock) -> float:
    """The independent variable's advance over one flight cycle (``navigation.h``; default:
    the period for time-scheduled plants, ds/dt at x0 times the period for a
    :class:`~fsw.plant.ScheduleRate` plant; NaN when neither: only the θ-D filter needs it)."""
    plant = scenario.plant
    if "h" in nav:
        h = nav["h"]
        if isinstance(h, bool) or not isinstance(h, (int, float)) or not 0 < h < float("inf"):
            raise ConfigError(f"key 'navigation.h': expected a positive number (the "
                              f"{plant.schedule[0]} advance of one cycle, {plant.schedule[1]}), "
                              f"got {h!r}")
        return float(h)
    if plant.schedule[0] == "t":
        return clock.period_s
    if isinstance(plant, ScheduleRate) and scenario.x0 is not None:
        h = float(plant.schedule_rate(scenario.x0)) * clock.period_s
        if not 0 < h < float("inf"):
            raise ConfigError(f"key 'navigation.h': the default, d{plant.schedule[0]}/dt at x0 "
                              f"times the period, is {h!r}, not a positive number; give it "
                              f"({plant.schedule[1]})")
        return h
    if scenario.cfg.estimator == "thetad":
        raise ConfigError(f"key 'navigation.h': the θ-D filter's table is sampled over one "
                          f"cycle's advance of {plant.schedule[0]}; give it "
                          f"({plant.schedule[1]})")
    return float("nan")


def check_covariance(value: np.ndarray, key: str, definite: bool) -> None:
    """Refuse a covariance that is not symmetric and positive (semi)definite, naming ``key``."""
    if not np.allclose(value, value.T, rtol=1e-12, atol=0.0):
        raise ConfigError(f"key '{key}': not symmetric")
    low = float(np.linalg.eigvalsh(0.5 * (value + value.T)).min())
    if low < 0 or (definite and low <= 0):
        raise ConfigError(f"key '{key}': not positive {'definite' if definite else 'semidefinite'}"
                          f" (smallest eigenvalue {low:.3g})")


def plant_file_record(scenario: Scenario) -> dict[str, str]:
    """A user plant's file and its SHA-256 (``plant_file``, ``plant_sha256``), for the log:
    replay loads a user plant only from a file given explicitly and with this hash
    (:mod:`replay.log_scenario`); nothing for thetad's built-in plants."""
    import hashlib
    import inspect

    cls = type(scenario.plant)
    if is_builtin_plant(cls):
        return {}
    try:
        path = Path(getattr(cls, "source_file", None) or inspect.getfile(cls))
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
    except (OSError, TypeError):
        return {}
    return {"plant_file": str(path), "plant_sha256": digest}

"""Assembling a run from a scenario: what both the simulator (``sim/``) and replay use.

Everything here reads a validated :class:`~config.scenario.Scenario` and derives one part of a
run, checking the keys that part is made of (each key is checked in one place): the weights,
the θ-D settings, the design inputs, the actuator limits, the vehicles (for
:func:`config.plan.plan_of`, which resolves them once into a run's plan), and the builders of
the flight side from a plan (the executive, the flight segment). Nothing here touches a truth
model: that is the simulator's side.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

import numpy as np

from config.plan import RunPlan, VehiclePlan
from config.scenario import CONFIG_VERSION, Scenario
from fsw.executive.budget import CycleBudget
from fsw.errors import ConfigError
from fsw.executive.flight_executive import FlightExecutive
from fsw.executive.flight_software import FlightSoftware
from fsw.gains import table as gain_table
from fsw.gains.design import DesignInputs
from fsw.estimation.base import NavigationSettings
from fsw.gains.table import GainTable
from fsw.laws.thetad import ThetaDSettings, native_sdc_of
from fsw.plant import (FrameModel, check_factorization, constant_split, declared_split,
                       evaluate_checked, is_builtin_plant, reference_context_of)
from fsw.executive.segment import FlightSegment, SingleVehicle
from fsw.weights import Weights, matrix_from_config

#: Builds the budget of one vehicle's flight software: ``budget_for(vehicle, budget_ns)``.
BudgetFactory = Callable[[str | None, int], CycleBudget]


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


def design_inputs_of(scenario: Scenario, x0: np.ndarray) -> DesignInputs:
    """The gain-table design inputs of a scenario from the initial flight-model state ``x0``
    (constant split per its ``split`` key), after checking the plant's SDC factorization
    around ``x0`` (``factorization_tol``)."""
    check_factorization(scenario.plant, x0, float(scenario.cfg.factorization_tol))
    return design_inputs_unchecked(scenario, x0)


def design_inputs_unchecked(scenario: Scenario, x0: np.ndarray) -> DesignInputs:
    """:func:`design_inputs_of` without the factorization check (the design cache's key: a
    cached design was checked when it was made, and its key holds the plant's code)."""
    return _design_inputs(scenario, *_split_of(scenario, x0))


def _split_of(scenario: Scenario, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The constant split (A0, g0) per the ``split`` key: the plant's declared one (else its
    A, B at x0), or A(x0), B(x0)."""
    if scenario.cfg.split == "declared":
        return constant_split(scenario.plant, x0)
    _, a_x0, b_x0 = evaluate_checked(scenario.plant, x0)
    return a_x0, b_x0


def _split_needs_x0(scenario: Scenario) -> bool:
    plant = scenario.plant
    return scenario.cfg.split != "declared" or any(v is None for v in declared_split(plant))


def _design_inputs(scenario: Scenario, a0: np.ndarray, g0: np.ndarray) -> DesignInputs:
    plant = scenario.plant
    return DesignInputs(
        plant_name=plant.name, plant_params=dict(plant.p), a0=a0, g0=g0,
        weights=weights_of(scenario), dt_ns=scenario.dt_ns, tf_ns=scenario.tf_ns,
        n_terms=scenario.cfg.n_terms, d_terms=scenario.cfg.d_terms is True, d_k=scenario.cfg.d_k,
        d_l=float(scenario.cfg.d_l), cond_max=float(scenario.cfg.cond_max),
        kappa_max=float(scenario.cfg.kappa_max), ill_conditioned=scenario.cfg.ill_conditioned,
        schedule=tuple(plant.schedule), form=form_of(scenario),
        **_reference_model_of(scenario))


def _reference_model_of(scenario: Scenario) -> dict:
    """The plant's time-varying reference model for a discrete design (J2: the linearization on
    the PCO along the predicted chief), or nothing (the constant split is sampled)."""
    plant = scenario.plant
    z0 = reference_context_of(plant) if form_of(scenario) == "discrete" else None
    if z0 is None:
        return {}
    return {"reference_dynamics": plant.reference_dynamics, "reference_z0": z0}


def form_of(scenario: Scenario) -> str:
    """The gain table's form: "discrete" (``discrete = true``: sampled at the grid step, the
    flight period for time-scheduled plants, the row step in X for the RLV) or "continuous"."""
    return "discrete" if scenario.cfg.discrete else "continuous"


def config_json(scenario: Scenario) -> str:
    """The resolved configuration as the log records it (``run.config``): canonical JSON."""
    from telemetry.jsonsafe import dumps

    return dumps(scenario.values, sort_keys=True)


def config_id(config: str) -> str:
    """A short id of a run's configuration (16 hex digits of the SHA-256 of ``config``, the
    :func:`config_json` string): its Rerun recording id, live, saved or replayed from its log,
    and the suffix of its default output folder. Another law or any other setting: another id."""
    import hashlib

    return hashlib.sha256(config.encode()).hexdigest()[:16]


def default_out_dir(scenario: Scenario, name: str | None = None, suffix: str = "") -> Path:
    """Where a run's products go by default: ``runs/NAME`` with ``--name``, else
    ``runs/<scenario>-<controller>-<8 digits of its config id>`` (every ``--set`` variant its
    own folder)."""
    from config.scenario import SAFE_NAME_WORDS, is_safe_name

    if name is not None:
        if not is_safe_name(name):
            raise ConfigError(f"--name {name!r}: expected {SAFE_NAME_WORDS}, not a path")
        return Path("runs") / name
    return Path("runs") / (f"{scenario.cfg.scenario}-{scenario.cfg.controller}-"
                           f"{config_id(config_json(scenario))[:8]}{suffix}")


def sdc_path(scenario: Scenario) -> str:
    """Where the law evaluates the plant's A(x), B(x): "numba", inside its compiled step (θ-D,
    either form, ``kernel`` and ``sdc_kernel`` "numba", over a plant with
    :meth:`fsw.plant.CompiledModel.native_sdc` on its compiled model), or "numpy", the plant's methods
    called around the step (the FSDRE, the numpy kernel, plants without compiled entries)."""
    cfg = scenario.cfg
    native = cfg.kernel == "numba" and native_sdc_of(scenario.plant, settings_of(scenario))
    return "numba" if native and cfg.controller == "thetad" else "numpy"


def run_metadata(scenario: Scenario, table: GainTable) -> dict[str, dict[str, str]]:
    """MCAP metadata records of a run: configuration, gain table, versions, seeds, command line."""
    import json
    import subprocess
    import sys

    import fsw
    from fsw.runtime.portable_kernels import kernel_report
    from telemetry.run_end import LOG_FORMAT

    try:
        revision = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                                  cwd=Path(__file__).resolve().parent, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        revision = ""
    return {
        "run": {"scenario": scenario.cfg.scenario, "controller": scenario.cfg.controller,
                "source": scenario.source,
                "config": config_json(scenario),
                "gain_table_hash": table.content_hash,
                "gain_table_meta": json.dumps(table.meta, sort_keys=True),
                "gain_table_grid": json.dumps(table.grid, sort_keys=True),   # in its own unit
                "package_version": fsw.__version__, "source_revision": revision or "unknown",
                "command_line": " ".join(sys.argv),
                "sensor_seed": str(scenario.cfg.sensor.get("seed", 0)),
                "model_path": scenario.plant.model_kernel, "sdc_path": sdc_path(scenario),
                "numerics": json.dumps(kernel_report(), sort_keys=True),
                "log_format": LOG_FORMAT,           # the log ends with its run_end record
                "config_version": str(CONFIG_VERSION),   # replay/migrations.py reads it
                **plant_file_record(scenario)},
    }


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


def load_table_for(scenario: Scenario, gains_path: str | os.PathLike[str],
                   x0: np.ndarray | None = None) -> GainTable:
    """Load the gain table the flight software boots from, refusing one not designed for what
    it flies: the scenario's design basis (:attr:`Scenario.nominal`: a campaign case flies its
    campaign's nominal table; otherwise the scenario itself), compared input by input
    (:func:`fsw.gains.match.first_difference`).

    ``x0`` is the basis's initial flight-model state (:func:`sim.engine.run.initial_state`); None
    uses the configured one, and where that is the truth's first measurement (``x0 =
    "measured"``) and the split depends on it, the split is not compared.

    Raises
    ------
    ConfigError
        The table differs from what this scenario would design (the first difference named).
    GainTableError
        The file is unreadable, damaged or altered.
    """
    from fsw.gains.match import first_difference

    table = gain_table.load(Path(gains_path))
    basis = scenario.nominal or scenario
    if table.dt_ns != basis.dt_ns or table.tf_ns != basis.tf_ns:
        raise ConfigError(f"gain table '{gains_path}': grid dt={table.dt_ns}, tf={table.tf_ns} "
                          f"(nano-units) does not match the scenario's dt={basis.dt_ns}, "
                          f"tf={basis.tf_ns}")
    x0 = basis.x0 if x0 is None else np.asarray(x0, dtype=float)
    plant, split_known = basis.plant, True
    if not _split_needs_x0(basis):
        a0, g0 = (np.asarray(v, dtype=float) for v in declared_split(plant))
    elif x0 is not None:
        a0, g0 = _split_of(basis, x0)
    else:
        split_known = False
        a0, g0 = np.zeros((plant.n, plant.n)), np.zeros((plant.n, plant.m))
    reason = first_difference(table, _design_inputs(basis, a0, g0), basis.cfg.d_terms, split_known)
    if reason is not None:
        raise ConfigError(f"gain table '{gains_path}' was not designed for this scenario: "
                          f"{reason}; design one for it (thetad design, or run without --gains)")
    return table


def measured_size(scenario: Scenario) -> int:
    """Length of the measured vector the flight software receives."""
    return scenario.plant.measurement_size or scenario.plant.n


def _default_budget(scenario: Scenario) -> BudgetFactory:
    return lambda _vehicle, budget_ns: CycleBudget(budget_ns, scenario.cfg.overrun)


def limits_of(scenario: Scenario):
    """The actuator's limits as the flight side knows them (``actuator.saturation`` and
    ``actuator.rate_limit``, per control), for the law's own limit and the D-term design."""
    from fsw.analysis.d_terms_auto import Limits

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


def with_auto_d_terms(scenario: Scenario, table: GainTable, x0: np.ndarray) -> GainTable:
    """``table`` with D terms chosen by :mod:`fsw.analysis.d_terms_auto` when the scenario asks
    (``d_terms = "auto"``); otherwise ``table`` itself."""
    if scenario.cfg.d_terms != "auto":
        return table
    if scenario.cfg.kind != "single" or scenario.cfg.controller != "thetad":
        raise ConfigError(f"key 'd_terms': \"auto\" predicts one vehicle's θ-D closed loop "
                          f"(kind {scenario.cfg.kind!r}, controller {scenario.cfg.controller!r} "
                          f"given); set d_terms = true or false")
    from fsw.analysis import d_terms_auto

    states = d_terms_auto.initial_states(tuple(scenario.plant.state_names), x0,
                                         dict(scenario.cfg.x0_envelope))
    k, l, report = d_terms_auto.choose(scenario.plant, table, settings_of(scenario), states,
                                       limits_of(scenario))
    return d_terms_auto.with_d_terms(table, k, l, report)


#: the ``navigation`` table's keys
NAVIGATION_KEYS = ("x0", "P0", "W", "V", "substeps")


def navigation_of(scenario: Scenario) -> NavigationSettings | None:
    """The estimator's settings (the ``navigation`` table), or None when ``estimator`` is
    ``none``. Defaults: ``x0`` the scenario's; ``V`` the sensor's declared noise squared
    (``sensor.noise_std``); ``P0`` = V; ``W`` = V / tf (over the whole horizon the process noise
    adds one measurement variance); every state measured (H = I); 4 RK4 substeps a cycle.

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
    unknown = sorted(set(nav) - set(NAVIGATION_KEYS))
    if unknown:
        raise ConfigError(f"key 'navigation': unknown entries {unknown}; known: "
                          f"{list(NAVIGATION_KEYS)}")
    if isinstance(plant, FrameModel) or cfg.kind != "single":
        raise ConfigError(f"key 'estimator': {cfg.estimator!r} flies on plants whose frame "
                          f"carries the flight-model state, one vehicle (not the plant "
                          f"'{plant.name}', kind {cfg.kind!r}, yet)")
    n = plant.n
    if measured_size(scenario) != n:
        raise ConfigError(f"key 'estimator': the frame carries {measured_size(scenario)} values "
                          f"for {n} states; a partial measurement is not taken yet")
    x0 = scenario.x0 if "x0" not in nav else np.asarray(nav["x0"], dtype=float)
    if x0 is None or np.shape(x0) != (n,) or not np.all(np.isfinite(x0)):
        raise ConfigError(f"key 'navigation.x0': expected {n} finite numbers "
                          f"({', '.join(plant.state_names)}), got {nav.get('x0', scenario.cfg.x0)!r}")
    if "V" in nav:
        V = matrix_from_config(nav["V"], n, "navigation.V")
    else:
        std = np.broadcast_to(np.asarray(cfg.sensor.get("noise_std", 0.0), dtype=float), (n,))
        if not np.all(std > 0):
            raise ConfigError("key 'navigation.V': the sensor declares no noise on every state "
                              "(sensor.noise_std); give the measurement noise covariance V")
        V = np.diag(std ** 2)
    P0 = matrix_from_config(nav["P0"], n, "navigation.P0") if "P0" in nav else V.copy()
    W = (matrix_from_config(nav["W"], n, "navigation.W") if "W" in nav
         else V / float(cfg.tf))
    for name, value, definite in (("V", V, True), ("P0", P0, True), ("W", W, False)):
        _check_covariance(value, f"navigation.{name}", definite)
    substeps = nav.get("substeps", 4)
    if isinstance(substeps, bool) or not isinstance(substeps, int) or not 1 <= substeps <= 1000:
        raise ConfigError(f"key 'navigation.substeps': expected an integer 1 ... 1000, got "
                          f"{substeps!r}")
    return NavigationSettings(x0=np.array(x0, dtype=float), P0=P0, W=W, V=V, H=np.eye(n),
                              substeps=substeps)


def _check_covariance(value: np.ndarray, key: str, definite: bool) -> None:
    """Refuse a covariance that is not symmetric and positive (semi)definite, naming ``key``."""
    if not np.allclose(value, value.T, rtol=1e-12, atol=0.0):
        raise ConfigError(f"key '{key}': not symmetric")
    low = float(np.linalg.eigvalsh(0.5 * (value + value.T)).min())
    if low < 0 or (definite and low <= 0):
        raise ConfigError(f"key '{key}': not positive {'definite' if definite else 'semidefinite'}"
                          f" (smallest eigenvalue {low:.3g})")


def estimator_of(plan: RunPlan):
    """The run's estimator (:mod:`fsw.estimation`), or None (``estimator = "none"``)."""
    from fsw.estimation.factory import make_estimator

    if plan.navigation is None:
        return None
    return make_estimator(plan.cfg.estimator, plan.plant, plan.navigation)


def certificate_of(scenario: Scenario):
    """The convergence certificate a run checks its guard trips against (key ``certificate``),
    or None."""
    if not scenario.cfg.certificate:
        return None
    from fsw.analysis.certificate import Certificate

    return Certificate.load(scenario.cfg.certificate)


def build_executive(plan: RunPlan, table: GainTable, budget: CycleBudget | None = None
                    ) -> FlightExecutive:
    """One vehicle's flight side: flight software (law, budget) under its executive, built from
    the run's plan and the loaded gain table (``budget``: default the plan's)."""
    scenario, clock = plan.scenario, plan.clock
    if budget is None:
        budget = CycleBudget(clock.budget_ns, scenario.cfg.overrun)
    fsw = FlightSoftware(scenario.plant, table, scenario.cfg.controller, plan.settings,
                         budget=budget, certificate=certificate_of(scenario),
                         command_limit=plan.command_limit, estimator=estimator_of(plan))
    try:
        return FlightExecutive(fsw, clock.telemetry_rate_hz, clock.mode_rate_hz,
                               scenario.cfg.safe_after_invalid, period_ns=clock.period_ns)
    except ConfigError as exc:             # name the scenario key behind the rate group
        text = str(exc).removeprefix("scheduler: ")
        key = ("telemetry_rate" if "'telemetry'" in text else
               "mode_rate" if "'modes'" in text else None)
        if key is None:
            raise
        raise ConfigError(f"key '{key}': {text}") from None


def vehicle_plan(scenario: Scenario) -> list[VehiclePlan]:
    """The vehicles of a run, in order: the one vehicle, or (``kind = "consensus"``) the leader
    (uncontrolled) and the followers (with :func:`build_flight` and :mod:`sim.engine.kinds`, the
    only places that tell the kinds apart)."""
    if scenario.cfg.kind == "consensus":
        from config.consensus import LEADER, follower_names, follower_states

        return [VehiclePlan(LEADER, scenario.x0, False)] + [
            VehiclePlan(name, x, True)
            for name, x in zip(follower_names(scenario), follower_states(scenario))]
    return [VehiclePlan(None, scenario.x0, True)]


def build_flight(plan: RunPlan, table: GainTable,
                 budget_for: BudgetFactory | None = None) -> FlightSegment:
    """The whole flight side of a run: one vehicle, or a formation (``kind = "consensus"``),
    every vehicle's flight software under its own executive. ``budget_for(vehicle, budget_ns)``
    builds each vehicle's budget (default: the plan's); verify passes one that replays."""
    scenario, budget_ns = plan.scenario, plan.clock.budget_ns
    budget_for = budget_for or _default_budget(scenario)
    if scenario.cfg.kind == "consensus":
        from config.consensus import build_formation

        return build_formation(scenario, lambda name: build_executive(
            plan, table, budget_for(name, budget_ns)))
    return SingleVehicle(build_executive(plan, table, budget_for(None, budget_ns)))

"""Building a run's flight side from its plan, and what a run records of its scenario.

The builders read a :class:`~config.plan.RunPlan` (every key already checked there): one
vehicle's executive, the whole flight segment (one vehicle or a formation). Beside them, what
the log and the products record: the configuration's canonical JSON and id, the default output
folder, the run's metadata. Nothing here touches a truth model: that is the simulator's side.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from config.plan import RunPlan, plant_file_record, settings_of
from config.scenario import CONFIG_VERSION, Scenario
from fsw.executive.budget import CycleBudget
from fsw.errors import ConfigError
from fsw.executive.flight_executive import FlightExecutive
from fsw.executive.flight_software import FlightSoftware
from fsw.gains.table import GainTable
from fsw.laws.thetad import native_sdc_of
from fsw.executive.segment import FlightSegment, SingleVehicle

#: Builds the budget of one vehicle's flight software: ``budget_for(vehicle, budget_ns)``.
BudgetFactory = Callable[[str | None, int], CycleBudget]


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


def _default_budget(plan: RunPlan) -> BudgetFactory:
    return lambda _vehicle, budget_ns: CycleBudget(budget_ns, plan.cfg.overrun)


def estimator_of(plan: RunPlan, table: GainTable):
    """The run's estimator (:mod:`fsw.estimation`), or None (``estimator = "none"``). The θ-D
    filter flies the filter table the gain table holds, once it is checked to be this run's
    design (for a campaign case, its nominal's: the case flies the nominal table); a gain table
    without one (an older file, or one designed for another estimator) makes the filter design
    its table now, about the gain table's split A0 (with input-disturbance states: the
    augmented plant about [[A0, g0], [0, 0]]), and its ``table_source`` says so."""
    from fsw.estimation.factory import make_estimator

    if plan.navigation is None:
        return None
    plant = plan.plant
    if plan.navigation.disturbance:                 # the disturbance as more states
        from fsw.estimation.augmented import InputDisturbed

        plant = InputDisturbed(plant)
    if plan.cfg.estimator != "thetad":
        return make_estimator(plan.cfg.estimator, plant, plan.navigation)
    from fsw.estimation.filter_table import (check_inputs, filter_inputs, filter_split,
                                             stored_filter)

    split = filter_split(table.arrays["a0"], table.arrays["g0"], plan.navigation)
    stored = stored_filter(table.meta, table.arrays)
    if stored is not None:            # flown as designed: for this run's (or its nominal's) inputs
        check_inputs(stored[1], filter_inputs(split, plan.table_basis.navigation))
    return make_estimator("thetad", plant, plan.navigation, split=split,
                          filter_table=None if stored is None else stored[0])


def build_executive(plan: RunPlan, table: GainTable, budget: CycleBudget | None = None
                    ) -> FlightExecutive:
    """One vehicle's flight side: flight software (law, budget) under its executive, built from
    the run's plan and the loaded gain table (``budget``: default the plan's)."""
    cfg, clock = plan.cfg, plan.clock
    if budget is None:
        budget = CycleBudget(clock.budget_ns, cfg.overrun)
    fsw = FlightSoftware(plan.plant, table, cfg.controller, plan.settings,
                         budget=budget, certificate=plan.certificate,
                         command_limit=plan.command_limit, estimator=estimator_of(plan, table))
    try:
        return FlightExecutive(fsw, clock.telemetry_rate_hz, clock.mode_rate_hz,
                               cfg.safe_after_invalid, period_ns=clock.period_ns)
    except ConfigError as exc:             # name the scenario key behind the rate group
        text = str(exc).removeprefix("scheduler: ")
        key = ("telemetry_rate" if "'telemetry'" in text else
               "mode_rate" if "'modes'" in text else None)
        if key is None:
            raise
        raise ConfigError(f"key '{key}': {text}") from None


def build_flight(plan: RunPlan, table: GainTable,
                 budget_for: BudgetFactory | None = None) -> FlightSegment:
    """The whole flight side of a run: one vehicle, or a formation (``kind = "consensus"``),
    every vehicle's flight software under its own executive. ``budget_for(vehicle, budget_ns)``
    builds each vehicle's budget (default: the plan's); verify passes one that replays."""
    budget_ns = plan.clock.budget_ns
    budget_for = budget_for or _default_budget(plan)
    if plan.formation is not None:
        from config.consensus import build_formation

        return build_formation(plan.formation, lambda name: build_executive(
            plan, table, budget_for(name, budget_ns)))
    return SingleVehicle(build_executive(plan, table, budget_for(None, budget_ns)))

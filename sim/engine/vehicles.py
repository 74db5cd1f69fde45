"""A run's vehicles as the truth side holds them: each one's truth model, sensor and actuator,
built from the run's plan."""

from __future__ import annotations

import numpy as np

from config.plan import RunPlan
from sim.engine.loop import VehicleModels
from fsw.errors import ConfigError
from fsw.interfaces import SensorFrame
from fsw.plant import prepared_state
from sim.environment.actuators import ActuatorModel
from sim.environment.process_noise import ProcessNoise, process_noise_density, process_noise_seed
from sim.environment.sensors import SensorModel
from sim.truth import truth_class


def make_truth(plan: RunPlan, x0: np.ndarray | None = None, substeps: int | None = None):
    """The run's truth model, built from its plan (``x0``: another initial state, for a
    formation's followers; ``substeps``: other than the plan's RK4 steps per cycle)."""
    scenario, w = plan.scenario, plan.weights
    return truth_class(scenario.cfg.truth).from_scenario(
        scenario.plant, scenario.x0 if x0 is None else x0, float(scenario.cfg.tf),
        plan.clock.truth_substeps if substeps is None else substeps, w.Q, w.R,
        scenario.cfg.truth_params, kernel=scenario.cfg.truth_kernel)


def initial_state(plan: RunPlan) -> np.ndarray:
    """x0 of the flight model: the configured one, or (``x0 = "measured"``) the plant's state for
    the truth's first, noise-free measurement (what Algorithm 1's x_initial is at t0; a
    context-carrying plant's t = 0 context is set on the way)."""
    if plan.scenario.x0 is not None:
        return plan.scenario.x0
    measured, schedule = make_truth(plan, substeps=1).measurement()
    return np.asarray(prepared_state(plan.plant, SensorFrame(0, measured, True, schedule)),
                      dtype=float)


def vehicles_of(plan: RunPlan) -> list[VehicleModels]:
    """Every vehicle's truth, sensor and actuator (the plan's vehicles: the one vehicle of a
    plant scenario, or a formation's leader and followers), and the truth's process noise when
    the scenario has one. Sensor seeds are ``sensor.seed + i`` for vehicle i (the one vehicle,
    or the leader, is 0); process-noise seeds likewise (sim/environment/process_noise.py)."""
    cfg, m = plan.cfg, plan.plant.m
    sensor_cfg = dict(cfg.sensor)
    seed = int(sensor_cfg.pop("seed", 0))
    W = process_noise_density(cfg.process_noise, plan.plant.n)
    noise_seed = process_noise_seed(cfg.process_noise, seed)
    F0 = None if W is None else plan.design.split_at(initial_state(plan))[0]   # kicks' shaping
    vehicles = [VehicleModels(v.name, make_truth(plan, v.x0),
                              SensorModel.from_config(plan.measured_size,
                                                      {**sensor_cfg, "seed": seed + i}),
                              ActuatorModel.from_config(m, cfg.actuator)
                              if v.controlled else None, m,
                              None if W is None else ProcessNoise(W, noise_seed + i, F0))
                for i, v in enumerate(plan.vehicles)]
    for v in vehicles:
        if v.process_noise is not None and not hasattr(v.truth, "perturb"):
            raise ConfigError(f"key 'process_noise': the truth '{cfg.truth}' takes no process "
                              f"noise")
    return vehicles

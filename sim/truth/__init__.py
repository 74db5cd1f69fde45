"""Truth simulators: they integrate the real dynamics between flight cycles.

Every truth model offers the same interface to the harness:

``from_scenario(plant, x0, tf, substeps, q, r, params)``
    build from a scenario (``params`` = its ``truth_params`` table);
``measurement() -> (x, schedule)``
    the flight-model state the sensor measures, and the gain-schedule value (None: time);
``propagate(u, dt_ns)``
    advance one flight cycle with the input held;
``done``
    the run is over (t ≥ tf, touchdown, envelope exit);
``state``, ``state_names``, ``state_units``
    the truth's own state (logged);
``state_cost``, ``control_cost``, ``terminal_state()``
    the running-cost integrals and the flight-model state for the terminal cost;
``outcome() -> dict``
    scenario outcomes for the summary (``touchdown`` …).
"""

from __future__ import annotations

from fsw.errors import ConfigError


def truth_class(name: str):
    """The truth model called ``name`` (``plant``: the plant's own f(x); ``rlv``; ``formation``)."""
    from sim.truth.formation import FormationTruth
    from sim.truth.plant_truth import PlantTruth
    from sim.truth.rlv import RlvTruth

    models = {"plant": PlantTruth, "rlv": RlvTruth, "formation": FormationTruth}
    if name not in models:
        raise ConfigError(f"key 'truth': {name!r}, expected one of {sorted(models)}")
    return models[name]

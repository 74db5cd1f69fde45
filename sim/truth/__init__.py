"""Truth simulators: they integrate the real dynamics between flight cycles.

Every truth model implements :class:`TruthModel` (the engine, sim/engine/loop.py, sees nothing
else):

``from_scenario(plant, x0, tf, substeps, q, r, params, kernel)``
    build from a scenario (``params`` = its ``truth_params`` table; ``kernel`` = its
    ``truth_kernel``: "numba" takes the compiled path where the model has one, ``path`` says
    which ran);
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
``state_and_costs``
    ``state`` followed by ``state_cost`` and ``control_cost``, one new array (what the loop's
    track keeps a cycle);
``outcome() -> dict``
    scenario outcomes for the summary (``touchdown`` …), of the kind ``OUTCOME`` names
    (:mod:`sim.truth.outcomes`: how generic code reads and accepts them).
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from fsw.errors import ConfigError


class TruthModel(Protocol):
    """The truth interface (module docstring): state, measurement, propagation, costs, outcome."""

    state_names: tuple[str, ...]
    state_units: tuple[str, ...]
    #: The outcome kind of its runs (a key of :data:`sim.truth.outcomes.OUTCOMES`).
    OUTCOME: str
    #: Which path integrates it: "numba" (compiled) or "numpy" (the readable reference).
    path: str

    @classmethod
    def from_scenario(cls, plant: Any, x0: np.ndarray | None, tf: float, substeps: int,
                      q: np.ndarray, r: np.ndarray, params: dict,
                      kernel: str = "numba") -> "TruthModel": ...

    @property
    def state(self) -> np.ndarray: ...

    @property
    def state_and_costs(self) -> np.ndarray: ...

    @property
    def done(self) -> bool: ...

    @property
    def state_cost(self) -> float: ...

    @property
    def control_cost(self) -> float: ...

    def measurement(self) -> tuple[np.ndarray, float | None]: ...

    def propagate(self, u: np.ndarray, dt_ns: int) -> None: ...

    def terminal_state(self) -> np.ndarray: ...

    def outcome(self) -> dict[str, Any]: ...


def truth_class(name: str):
    """The truth model called ``name`` (``plant``: the plant's own f(x); ``rlv``; ``formation``);
    only its own module is imported (a run does not load the other scenarios' truths)."""
    if name == "plant":
        from sim.truth.plant_truth import PlantTruth

        return PlantTruth
    if name == "rlv":
        from sim.truth.rlv import RlvTruth

        return RlvTruth
    if name == "formation":
        from sim.truth.formation import FormationTruth

        return FormationTruth
    raise ConfigError(f"key 'truth': {name!r}, expected one of {sorted(TRUTH_MODELS)}")


#: the names of the truth models (:func:`truth_class`)
TRUTH_MODELS = ("formation", "plant", "rlv")

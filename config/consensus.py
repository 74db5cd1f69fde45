"""The ``[consensus]`` table of a leader–follower scenario (seed 4.1): validated once, and the
formation's flight side built from it."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from config.scenario import Scenario
from fsw.formation.consensus import ConsensusFollower, ConsensusGraph, Formation
from fsw.errors import ConfigError
from fsw.executive.flight_executive import FlightExecutive

CONSENSUS_KEYS = ("followers", "names", "adjacency", "pinning", "coupling", "delay_cycles",
                  "length_km", "time_unit_s")

#: The uncontrolled vehicle of a formation.
LEADER = "leader"


def consensus_config(scenario: Scenario) -> dict[str, Any]:
    """The scenario's ``consensus`` table, its keys checked."""
    cfg = scenario.cfg.consensus
    unknown = sorted(set(cfg) - set(CONSENSUS_KEYS))
    if unknown:
        raise ConfigError(f"key 'consensus': unknown entries {unknown}; known: {list(CONSENSUS_KEYS)}")
    for key in ("followers", "adjacency", "pinning", "coupling"):
        if key not in cfg:
            raise ConfigError(f"key 'consensus.{key}' is required")
    return cfg


def follower_names(scenario: Scenario) -> list[str]:
    """The followers' names (``consensus.names``, default follower1 … followerN)."""
    cfg = consensus_config(scenario)
    return list(cfg.get("names", [f"follower{i + 1}" for i in range(len(cfg["followers"]))]))


def follower_states(scenario: Scenario) -> list[np.ndarray]:
    """The followers' initial states (state units), one per name."""
    cfg = consensus_config(scenario)
    plant = scenario.plant
    states = [np.asarray(f, dtype=float) for f in cfg["followers"]]
    names = follower_names(scenario)
    if len(names) != len(states) or any(f.shape != (plant.n,) for f in states):
        raise ConfigError(f"key 'consensus.followers': expected {len(names)} states of {plant.n} "
                          f"entries")
    return states


def graph_of(scenario: Scenario) -> ConsensusGraph:
    """The validated communication graph."""
    cfg = consensus_config(scenario)
    return ConsensusGraph.from_config(cfg["adjacency"], cfg["pinning"], follower_names(scenario))


def build_formation(scenario: Scenario,
                    executive_for: Callable[[str], FlightExecutive]) -> Formation:
    """Every follower's flight software (one executive each, from ``executive_for(name)``)."""
    cfg = consensus_config(scenario)
    graph = graph_of(scenario)
    followers = [ConsensusFollower(i, graph, executive_for(name), float(cfg["coupling"]),
                                   int(cfg.get("delay_cycles", 0)))
                 for i, name in enumerate(graph.names)]
    return Formation(LEADER, followers)

"""The ``[consensus]`` table of a leader–follower scenario (seed 4.1): resolved once into a
:class:`FormationPlan` (:func:`formation_of`, for the run's plan), and the formation's flight
side built from that plan (:func:`build_formation`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from config.scenario import Scenario
from fsw.formation.consensus import ConsensusFollower, ConsensusGraph, Formation
from fsw.errors import ConfigError
from fsw.executive.flight_executive import FlightExecutive

CONSENSUS_KEYS = ("followers", "names", "adjacency", "pinning", "coupling", "delay_cycles",
                  "length_km", "time_unit_s")

#: The uncontrolled vehicle of a formation.
LEADER = "leader"


@dataclass(frozen=True)
class FormationPlan:
    """A formation as its run flies it.

    Attributes
    ----------
    names : tuple of str
        The followers' names (``consensus.names``, default follower1 … followerN).
    states : tuple of (n,) arrays
        The followers' initial states, state units, one per name.
    graph : ConsensusGraph
        The validated communication graph (a spanning tree rooted at the leader).
    coupling : float
        The consensus coupling gain.
    delay_cycles : int
        Cycles a neighbour's broadcast takes to arrive.
    length_km : float
        The length unit in km (for docking errors in km).
    """

    names: tuple[str, ...]
    states: tuple[np.ndarray, ...]
    graph: ConsensusGraph
    coupling: float
    delay_cycles: int
    length_km: float


def formation_of(scenario: Scenario) -> FormationPlan:
    """The scenario's ``consensus`` table, every key checked, resolved."""
    cfg = scenario.cfg.consensus
    unknown = sorted(set(cfg) - set(CONSENSUS_KEYS))
    if unknown:
        raise ConfigError(f"key 'consensus': unknown entries {unknown}; known: {list(CONSENSUS_KEYS)}")
    for key in ("followers", "adjacency", "pinning", "coupling"):
        if key not in cfg:
            raise ConfigError(f"key 'consensus.{key}' is required")
    n = scenario.plant.n
    states = [np.asarray(f, dtype=float) for f in cfg["followers"]]
    names = list(cfg.get("names", [f"follower{i + 1}" for i in range(len(states))]))
    if len(names) != len(states) or any(f.shape != (n,) for f in states):
        raise ConfigError(f"key 'consensus.followers': expected {len(names)} states of {n} "
                          f"entries")
    graph = ConsensusGraph.from_config(cfg["adjacency"], cfg["pinning"], names)
    return FormationPlan(names=tuple(names), states=tuple(states), graph=graph,
                         coupling=float(cfg["coupling"]),
                         delay_cycles=int(cfg.get("delay_cycles", 0)),
                         length_km=float(cfg.get("length_km", 9000.0)))


def build_formation(formation: FormationPlan,
                    executive_for: Callable[[str], FlightExecutive]) -> Formation:
    """Every follower's flight software (one executive each, from ``executive_for(name)``)
    over the formation's communication graph."""
    graph = formation.graph
    followers = [ConsensusFollower(i, graph, executive_for(name), formation.coupling,
                                   formation.delay_cycles)
                 for i, name in enumerate(graph.names)]
    return Formation(LEADER, followers)

"""Leader–follower consensus (seed 4.1): the communication graph and a follower's flight software.

Followers i = 1 … N; the leader is node 0 and is not controlled. Follower i's consensus error
(seed eq. 4.5) is

    e_i = Σ_j w_ij (x_i − x_j) + g_i (x_i − x_0),

with w_ij > 0 when follower i receives follower j's state (an edge j → i) and g_i > 0 when it
receives the leader's (it is pinned). The command is u_i = −c K(x_i) e_i with
K(x_i) = R⁻¹Bᵀ(T0 + T1(x_i) + T2(x_i)) (seed eq. 4.7): the law's gain evaluated at the follower's
own state, applied to its error. Each follower runs its own law instance over the shared table.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from typing import Mapping

from fsw.formation.consensus_native import consensus_error
from fsw.errors import ConfigError
from fsw.executive.flight_executive import FlightExecutive
from fsw.executive.flight_software import CycleRecord
from fsw.interfaces import ActuatorCommand, SensorFrame


_F64 = np.dtype(np.float64)        # (a dtype compares faster with a dtype than with a type)


@dataclass(frozen=True)
class ConsensusGraph:
    """Adjacency weights ``w`` (N, N), w[i, j] = weight of edge j → i, and pinning gains ``g`` (N)."""

    w: np.ndarray
    g: np.ndarray
    names: tuple[str, ...]

    @classmethod
    def from_config(cls, adjacency: object, pinning: object, names: list[str]) -> "ConsensusGraph":
        """Validate the graph: square non-negative weights with a zero diagonal, non-negative
        pinning, and a spanning tree rooted at the leader.

        Raises
        ------
        ConfigError
            Naming the bad entry, or the followers the leader's information cannot reach.
        """
        n = len(names)
        try:
            w = np.array(adjacency, dtype=float)          # own copies, read-only: the graph's
            g = np.array(pinning, dtype=float)            # in-edges are listed once
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"key 'consensus': adjacency and pinning must be numeric: {exc}") from exc
        if w.shape != (n, n):
            raise ConfigError(f"key 'consensus.adjacency': shape {w.shape}, expected ({n}, {n}) "
                              f"for followers {names}")
        if g.shape != (n,):
            raise ConfigError(f"key 'consensus.pinning': shape {g.shape}, expected ({n},)")
        if np.any(w < 0) or np.any(g < 0) or not np.all(np.isfinite(w)) or not np.all(np.isfinite(g)):
            raise ConfigError("key 'consensus': weights and pinning gains must be finite and >= 0")
        if np.any(np.diag(w) != 0):
            raise ConfigError(f"key 'consensus.adjacency': self loops on the diagonal "
                              f"{np.diag(w).tolist()} (expected zeros)")
        reached = set(np.flatnonzero(g > 0).tolist())
        frontier = list(reached)
        while frontier:
            j = frontier.pop()
            for i in np.flatnonzero(w[:, j] > 0).tolist():
                if i not in reached:
                    reached.add(i)
                    frontier.append(i)
        missing = [names[i] for i in range(n) if i not in reached]
        if missing:
            raise ConfigError(f"key 'consensus': the graph has no spanning tree rooted at the leader: "
                              f"{missing} cannot receive the leader's information")
        w.flags.writeable = g.flags.writeable = False
        return cls(w, g, tuple(names))

    @cached_property
    def _in_edges(self) -> tuple[tuple[tuple[int, np.float64], ...], ...]:
        """Per follower i, its neighbours j (ascending) with their weights w[i, j] > 0."""
        return tuple(tuple((int(j), self.w[i, j]) for j in np.flatnonzero(self.w[i] > 0))
                     for i in range(len(self.names)))

    @cached_property
    def _in_edge_arrays(self) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
        """:attr:`_in_edges` as arrays (neighbour indices int64, weights float64) per follower,
        for :func:`fsw.formation.consensus_native.consensus_error`."""
        return tuple((np.array([j for j, _ in edges], dtype=np.int64),
                      np.array([w for _, w in edges], dtype=float)) for edges in self._in_edges)

    def error(self, i: int, x_i: np.ndarray, peers: np.ndarray | Mapping[int, np.ndarray],
              x_leader: np.ndarray | None) -> np.ndarray:
        """Consensus error e_i from follower i's state, its neighbours' (``peers[j]``: follower
        j's state) and (if pinned) the leader's: the readable path
        (:func:`fsw.formation.consensus_native.consensus_error` is its compiled twin)."""
        e = np.zeros(x_i.shape)
        for j, w_ij in self._in_edges[i]:
            e += w_ij * (x_i - peers[j])
        if self.g[i] > 0:
            e += self.g[i] * (x_i - x_leader)
        return e


class ConsensusFollower:
    """Flight software of follower ``index`` under its executive: receives its own frame and its
    neighbours' broadcast states (optionally delayed by ``delay_cycles``), computes e_i and
    commands u_i = −c K(x_i) e_i (the executive's modes, rate groups and budget apply)."""

    def __init__(self, index: int, graph: ConsensusGraph, executive: FlightExecutive,
                 coupling: float, delay_cycles: int = 0) -> None:
        if not coupling > 0:
            raise ConfigError(f"key 'consensus.coupling': {coupling!r}, expected > 0")
        if isinstance(delay_cycles, bool) or not isinstance(delay_cycles, int) or delay_cycles < 0:
            raise ConfigError(f"key 'consensus.delay_cycles': {delay_cycles!r}, expected an integer >= 0")
        self.index = index
        self.name = graph.names[index]
        self.graph = graph
        self.executive = executive
        self.fsw = executive.fsw
        self.coupling = float(coupling)
        self.pinned = bool(graph.g[index] > 0)
        self._inbox: deque[tuple[np.ndarray, np.ndarray | None]] = deque(
            maxlen=delay_cycles + 1)
        self._edges = graph._in_edge_arrays[index]
        self._g = float(graph.g[index])
        self._warm_compiled(executive.fsw.plant.n)

    def _warm_compiled(self, n: int) -> None:
        """Call the compiled error once on zero states: numba loads a compiled function from
        its cache at its first call, paid here at boot, not in cycle 0."""
        x, scratch = np.zeros(n), np.zeros((2, n))
        neighbours, weights = self._edges
        consensus_error(x, np.zeros((len(self.graph.names), n)), neighbours, weights, self._g,
                        x, self.coupling, scratch[0], scratch[1])

    def _peers_shape(self, x_i: np.ndarray) -> tuple[int, ...]:
        """The shape the compiled error needs of the stacked states: a row per follower."""
        return (len(self.graph.names), *x_i.shape)

    def on_frames(self, own: SensorFrame, peers: np.ndarray,
                  leader: np.ndarray | None) -> tuple[ActuatorCommand, CycleRecord, np.ndarray]:
        """One cycle: returns the command, the record and the consensus error used. ``peers``:
        the followers' broadcast states, one row each (float64, in :attr:`ConsensusGraph.names`
        order); ``leader``: the leader's."""
        self._inbox.append((peers, leader if self.pinned else None))
        peers_used, leader_used = self._inbox[0]
        x_i = own.x
        if (isinstance(peers_used, np.ndarray) and x_i.dtype == _F64
                and peers_used.dtype == _F64 and peers_used.shape == self._peers_shape(x_i)
                and (leader_used.dtype == _F64 and leader_used.shape == x_i.shape
                     if leader_used is not None else self._g == 0.0)):   # compiled, same bits
            e, feedback = np.empty(x_i.shape[0]), np.empty(x_i.shape[0])
            neighbours, weights = self._edges
            consensus_error(x_i, peers_used, neighbours, weights, self._g,
                            x_i if leader_used is None else leader_used, self.coupling,
                            e, feedback)
        else:                                                 # the readable path names it
            e = self.graph.error(self.index, x_i, peers_used, leader_used)
            feedback = self.coupling * e
        command = self.executive.tick(own, feedback=feedback)
        return command, self.executive.last_record, e


class Formation:
    """The flight segment of a leader–follower run (:class:`fsw.executive.segment.FlightSegment`): the
    leader is observed (its broadcast state), every follower is controlled. The states each
    follower broadcasts are its measured states of the same cycle."""

    def __init__(self, leader: str, followers: list[ConsensusFollower]) -> None:
        self.leader = leader
        self.followers = followers
        self.controlled = tuple(f.name for f in followers)
        self.observed = (leader, *self.controlled)
        self.executives = {f.name: f.executive for f in followers}
        #: Consensus error e_i used by each follower, per cycle (telemetry).
        self.errors: list[list[np.ndarray]] = []

    def step(self, frames: Mapping[str, SensorFrame]) -> dict[str, ActuatorCommand]:
        peers = np.array([frames[name].x for name in self.controlled], dtype=float)
        leader = frames[self.leader].x
        out, errors = {}, []
        for f in self.followers:
            out[f.name], _, e = f.on_frames(frames[f.name], peers, leader)
            errors.append(e)
        self.errors.append(errors)
        return out

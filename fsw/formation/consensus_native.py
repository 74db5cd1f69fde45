"""Compiled (numba) consensus error of one follower (:meth:`fsw.formation.consensus.ConsensusGraph.error`,
the readable path, in the same operations in the same order: the same bits, tested)."""

from __future__ import annotations

from numba import njit


@njit(cache=True)
def consensus_error(x_i, peers, neighbours, weights, g_i, x_leader, coupling, e, feedback):
    """e = Σ_j w_ij (x_i − x_j) + g_i (x_i − x_0) over follower i's ``neighbours`` (their rows
    in ``peers``, with ``weights``; the pinned term when g_i > 0, ``x_leader`` the leader's
    state), and ``feedback`` = coupling · e, into the caller's arrays ``e`` and ``feedback``."""
    n = x_i.shape[0]
    for k in range(n):
        e[k] = 0.0
    for edge in range(neighbours.shape[0]):
        j, w = neighbours[edge], weights[edge]
        for k in range(n):
            e[k] += w * (x_i[k] - peers[j, k])
    if g_i > 0:
        for k in range(n):
            e[k] += g_i * (x_i[k] - x_leader[k])
    for k in range(n):
        feedback[k] = coupling * e[k]

"""Four-satellite docking by consensus: the graph, the acceptance outcome, both laws."""

import json

import numpy as np
import pytest

from fsw.formation.consensus import ConsensusGraph
from fsw.errors import ConfigError
from sim.app.main import main

NAMES = ["sat2", "sat3", "sat4"]


def test_the_decided_graph_is_accepted_and_errors_follow_eq_4_5():
    g = ConsensusGraph.from_config([[0, 0, 0], [1, 0, 1], [0, 0, 0]], [1, 0, 1], NAMES)
    x = {0: np.full(6, 1.0), 1: np.full(6, 2.0), 2: np.full(6, 4.0)}
    leader = np.zeros(6)
    assert np.allclose(g.error(0, x[0], x, leader), 1.0)                # pinned only
    assert np.allclose(g.error(1, x[1], x, None), (2 - 1) + (2 - 4))     # listens to 2 and 4


def test_the_compiled_error_is_the_readable_one_to_the_bit():
    from fsw.formation.consensus_native import consensus_error

    rng = np.random.default_rng(7)
    for _ in range(50):
        w = rng.uniform(0.0, 3.0, (3, 3)) * (rng.random((3, 3)) < 0.6)
        np.fill_diagonal(w, 0.0)
        pin = rng.uniform(0.5, 2.0, 3) * (rng.random(3) < 0.7)
        pin[0] = max(pin[0], 1.0)
        w[1, 0], w[2, 1] = max(w[1, 0], 0.5), max(w[2, 1], 0.5)      # a spanning tree
        g = ConsensusGraph.from_config(w.tolist(), pin.tolist(), NAMES)
        peers = rng.standard_normal((3, 6)) * 10.0 ** rng.uniform(-3, 3, (3, 1))
        leader = rng.standard_normal(6)
        for i in range(3):
            x_leader = leader if pin[i] > 0 else None
            readable = g.error(i, peers[i], peers, x_leader)
            e, feedback = np.empty(6), np.empty(6)
            neighbours, weights = g._in_edge_arrays[i]
            consensus_error(peers[i], peers, neighbours, weights, float(g.g[i]),
                            peers[i] if x_leader is None else x_leader, 0.7, e, feedback)
            assert np.array_equal(e, readable) and np.array_equal(feedback, 0.7 * readable)


@pytest.mark.parametrize("adj, pin, fragment", [
    ([[0, 0, 0], [1, 0, 0], [0, 0, 0]], [1, 0, 0], "['sat4'] cannot receive"),
    ([[0, 0, 0], [0, 0, 0], [0, 0, 0]], [0, 0, 0], "no spanning tree"),
    ([[1, 0, 0], [1, 0, 1], [0, 0, 0]], [1, 0, 1], "self loops"),
    ([[0, 0], [1, 0]], [1, 0], "shape"),
    ([[0, 0, 0], [1, 0, -1], [0, 0, 0]], [1, 0, 1], ">= 0"),
])
def test_bad_graphs_are_rejected(adj, pin, fragment):
    with pytest.raises(ConfigError, match=fragment.replace("[", r"\[").replace("]", r"\]")):
        ConsensusGraph.from_config(adj, pin, NAMES)


def test_a_graph_without_spanning_tree_exits_2_before_running(capsys, tmp_path):
    code = main(["run", "consensus", "--set", "consensus.pinning=[1,0,0]", "--out-dir", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and "no spanning tree" in err and "sat4" in err


def _run(capsys, tmp_path, *extra):
    code = main(["run", "consensus", "--json", "--out-dir", str(tmp_path), *extra])
    assert code == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.slow
def test_docking_errors_below_2e_3_and_the_laws_agree(capsys, tmp_path):
    td = _run(capsys, tmp_path)
    fs = _run(capsys, tmp_path, "--controller", "fsdre")
    for summary in (td, fs):
        assert max(summary["docking"]["position_error"]) < 2e-3
        assert len(summary["cost"]) == 3
    assert np.allclose(td["cost"], fs["cost"], rtol=1e-4)
    assert np.allclose(td["docking"]["position_error"], fs["docking"]["position_error"], rtol=1e-3)
    km = np.array(td["docking"]["position_error_km"])
    assert np.allclose(km, np.array(td["docking"]["position_error"]) * 9000.0)


def test_exchange_delay_changes_the_outcome(capsys, tmp_path):
    short = ["--set", "tf=1.0"]
    base = _run(capsys, tmp_path, *short)
    zero = _run(capsys, tmp_path, *short, "--set", "consensus.delay_cycles=0")
    delayed = _run(capsys, tmp_path, *short, "--set", "consensus.delay_cycles=5")
    assert zero["cost"] == base["cost"]
    assert all(a != b for a, b in zip(base["cost"], delayed["cost"]))
    assert delayed["config"]["consensus"]["coupling"] == 0.2        # the other entries kept

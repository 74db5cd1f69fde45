"""Automatic D terms (d_terms = "auto") and the flight software's own command limit."""

import numpy as np
import pytest

from config.scenario import load_scenario
from fsw.errors import ConfigError
from fsw.gains import table as gain_table
from fsw.analysis.d_terms_auto import candidates, initial_states
from sim.engine.run import design_for, run_scenario
from sim.engine.summary import format_text, summarize

RLV_X0 = [-0.5235987755982988, 10000.0, 0.17453292519943295]


def _rlv(v0, **over):
    return load_scenario("rlv", {"x0": [v0] + RLV_X0, "actuator": {"saturation": 0.2},
                                 "input_limit": "saturate", **over})


@pytest.mark.slow
def test_rlv_at_250_fts_lands_with_automatic_d_terms_and_not_without(tmp_path):
    """α̇ saturated at 0.2 rad/s: without D terms θ-D reaches the ground 2,200 ft short at
    v0 = 250 ft/s; with the D terms the design chooses it lands, and the command stays within
    the limit."""
    plain = summarize(run_scenario(_rlv(250.0), tmp_path / "a.npz"))
    auto = summarize(run_scenario(_rlv(250.0, d_terms="auto"), tmp_path / "b.npz"))
    assert not plain["touchdown"]["ok"]
    assert auto["touchdown"]["ok"] and auto["touchdown"]["reached_x_final"]
    assert max(auto["u_max_abs"]) <= 0.2
    chosen = auto["gain_table"]["d_terms_auto"]["chosen"]
    assert chosen["k"] > 0.0 and auto["gain_table"]["d_k"] == chosen["k"]
    assert "D terms (auto)" in format_text(auto)


def test_the_table_records_the_choice_and_it_survives_a_reload(tmp_path):
    scenario = load_scenario("benchmark2d", {"x0": [10.0, 10.0], "tf": 0.2, "guard": "off",
                                             "d_terms": "auto", "actuator": {"saturation": 300}})
    table = design_for(scenario)
    auto = table.meta["d_terms_auto"]
    assert auto["candidates"] == len(candidates(0.2)) and auto["saturation"] == [300.0, 300.0]
    k, l = auto["chosen"]["k"], auto["chosen"]["l"]
    s = table.arrays["t_ns"][:table.cycles] * 1e-9
    assert np.array_equal(table.arrays["eps"][:, 0], 1.0 - k * np.exp(-l * s))
    path = tmp_path / "gains.npz"
    gain_table.save(table, path)
    again = gain_table.load(path, table.content_hash)
    assert again.meta["d_terms_auto"] == auto


def test_initial_state_envelope_is_x0_and_the_box_corners():
    states = initial_states(("x1", "x2"), np.array([1.0, 2.0]), {"x1": [0.0, 3.0]})
    assert states.tolist() == [[0.0, 2.0], [1.0, 2.0], [3.0, 2.0]]
    assert len(initial_states(("a", "b", "c"), np.zeros(3), {"a": [-1, 1], "c": [-1, 1]})) == 5
    with pytest.raises(ConfigError, match="x9"):
        initial_states(("x1", "x2"), np.zeros(2), {"x9": [0.0, 1.0]})


def test_the_flight_software_limits_its_command_and_says_so(tmp_path):
    base = {"x0": [10.0, 10.0], "tf": 0.2, "guard": "off", "actuator": {"saturation": 300}}
    free = run_scenario(load_scenario("benchmark2d", base), tmp_path / "a.npz")
    held = run_scenario(load_scenario("benchmark2d", {**base, "input_limit": "saturate"}),
                        tmp_path / "b.npz")
    assert np.max(np.abs(free.u)) > 1e4 and np.max(np.abs(held.u)) == 300.0
    limited = [e == "command_limited" for e in held.events]
    assert any(limited) and limited == list(np.any(np.abs(free.u) > 300.0, axis=1))
    # the actuator clipped the same inputs either way: the truth saw the same thing
    assert np.array_equal(free.u_applied, held.u_applied) and np.array_equal(free.x, held.x)


@pytest.mark.parametrize("over, word", [
    ({"input_limit": "saturate"}, "needs actuator.saturation"),
    ({"d_terms": "auto", "guard": "hold"}, "'hold' guard"),
    ({"d_terms": "maybe"}, "auto"),
])
def test_bad_settings_are_named(over, word, tmp_path):
    with pytest.raises(ConfigError, match=word):
        run_scenario(load_scenario("benchmark2d", {"tf": 0.05, **over}), tmp_path / "g.npz")


def test_automatic_d_terms_refuse_a_plant_with_a_context():
    with pytest.raises(ConfigError, match="time-varying context"):
        design_for(load_scenario("j2formation", {"horizon": "", "tf": 100.0,
                                                 "d_terms": "auto"}))


def test_a_limited_run_with_automatic_d_terms_verifies_bit_for_bit(capsys, tmp_path):
    """The log carries the chosen table and the configuration: re-execution limits the same
    commands the same way."""
    import json

    from sim.app.main import main

    argv = ["run", "benchmark2d", "--set", "x0=[10,10]", "--set", "tf=0.1", "--set",
            "guard=\"off\"", "--set", "d_terms=\"auto\"", "--set", "input_limit=\"saturate\"",
            "--set", "actuator={saturation=300}", "--json", "--out-dir", str(tmp_path)]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["events"].get("command_limited", 0) > 0
    assert main(["verify", str(tmp_path / "run.mcap"), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] and report["commands_compared"] == 100 and report["max_rel_diff"] == 0.0


def test_one_term_needs_no_d_terms_and_emphasis_counts_as_d_terms():
    one = design_for(load_scenario("benchmark2d", {"x0": [10.0, 10.0], "tf": 0.1,
                                                   "n_terms": 1, "d_terms": "auto"}))
    assert one.meta["d_k"] == 0.0 and not one.meta["d_terms"]
    assert one.meta["d_terms_auto"]["chosen"] is None
    from fsw.analysis.d_terms_auto import with_d_terms

    three = design_for(load_scenario("benchmark2d", {"tf": 0.1}))
    emphasis = with_d_terms(three, -0.1, 4.0, {"rule": "test"})
    assert emphasis.meta["d_terms"] and emphasis.arrays["eps"][0, 0] == pytest.approx(1.1)


def test_automatic_d_terms_refuse_what_they_cannot_predict():
    for over in ({"controller": "fsdre"}, ):
        with pytest.raises(ConfigError, match="one vehicle's θ-D"):
            design_for(load_scenario("benchmark2d", {"tf": 0.05, "d_terms": "auto", **over}))
    with pytest.raises(ConfigError, match="one vehicle's θ-D"):
        design_for(load_scenario("consensus", {"d_terms": "auto"}))


def test_inspect_shows_the_automatic_choice_from_the_log(capsys, tmp_path):
    from sim.app.main import main

    assert main(["run", "benchmark2d", "--set", "x0=[10,10]", "--set", "tf=0.05", "--set",
                 "d_terms=\"auto\"", "--out-dir", str(tmp_path)]) == 0
    capsys.readouterr()
    assert main(["inspect", str(tmp_path / "run.mcap")]) == 0
    line = [l for l in capsys.readouterr().out.splitlines() if l.startswith("D terms")]
    assert len(line) == 1 and "candidates" in line[0]

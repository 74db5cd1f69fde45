"""Every bad input has a defined outcome (docs/reliability.md): a clear error before the run, or a
counted, logged degradation during it. One test (or one parameter) per row of the table."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from fsw.errors import DesignError
from sim.app.main import EXIT_BAD_INPUT, main
from sim.engine.run import run_scenario
from config.scenario import load_scenario


def _error(capsys, *argv) -> str:
    assert main(list(argv)) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.startswith("thetad: error: ") and err.count("\n") == 1 and "Traceback" not in err
    return err


# --- configuration ------------------------------------------------------------------------

CONFIG_CASES = {
    "unknown key": (["--set", "bogus=1"], "unknown key 'bogus'"),
    "wrong type": (["--set", 'tf="abc"'], "key 'tf': expected a positive number of seconds up to 1e+08, got 'abc'"),
    "wrong shape": (["--set", "x0=[1,2,3]"], "key 'x0': 3 entries [1, 2, 3], expected 2"),
    "Q not symmetric": (["--set", "Q=[[1,2],[3,4]]"], "key 'Q': matrix is not symmetric"),
    "Q not PSD": (["--set", "Q=[-1,1]"], "key 'Q': not positive semidefinite (smallest eigenvalue -1)"),
    "S_f not PSD": (["--set", "S_f=[[1,0],[0,-1]]"], "key 'S_f': not positive semidefinite"),
    "R not PD": (["--set", "R=[0,1]"], "key 'R': not positive definite (smallest eigenvalue 0)"),
    "rate not dividing the base tick": (["--set", "telemetry_rate=7"],
                                        "key 'telemetry_rate': rate group 'telemetry' at 7.0 Hz does not divide"),
    "dt not dividing tf": (["--set", "dt=0.0003"], "dt = 0.0003 s does not divide tf = 4.0 s"),
    "non-positive horizon": (["--set", "tf=0"], "key 'tf': expected a positive number of seconds up to 1e+08, got 0"),
    "negative horizon": (["--set", "tf=-1"], "key 'tf': expected a positive number of seconds up to 1e+08, got -1"),
    "non-finite initial state": (["--set", "x0=[1,nan]"], "f(x) at x=[1.0, nan]: contains a non-finite entry"),
    "unknown fault kind": (["--set", 'faults=[{kind="meteor"}]'], "key 'faults[0].kind': 'meteor'"),
    "fault window reversed": (["--set", 'faults=[{kind="sensor_nan", start_s=2, end_s=1}]'],
                              "key 'faults[0]': end_s = 1.0 is not after start_s = 2.0"),
    "fault bias of the wrong size": (["--set", 'faults=[{kind="sensor_bias", bias=[1,2,3]}]'],
                                     "key 'faults[0].bias': [1, 2, 3], expected a finite number or 2"),
    "bad MAVLink target": (["--mavlink", "udp:localhost"], "expected tlog:PATH or udp:HOST:PORT"),
    # unbounded values (each used to end in a traceback or to run for ever)
    "infinite horizon": (["--set", "tf=inf"], "key 'tf': expected a positive number of seconds "
                                              "up to 1e+08, got inf"),
    "infinite step": (["--set", "dt=inf"], "key 'dt': expected a positive number"),
    "a budget beyond any": (["--set", "budget_us=1e30"], "key 'budget_us': expected a number of "
                                                         "microseconds from 0 to 1e+14"),
    "infinite truth rate": (["--set", "truth_rate=inf"], "key 'truth_rate': expected a rate in Hz"),
    "a million truth substeps": (["--set", "truth_substeps=1000000"],
                                 "key 'truth_substeps': expected an integer from 1 to 10000"),
    "a vanishing acceleration": (["--set", 'pacing="realtime"', "--accel", "1e-300"],
                                 "key 'accel': expected an acceleration factor from 0.001"),
    "a negative sensor seed": (["--set", "sensor.seed=-1"],
                               "key 'sensor.seed': expected an integer from 0 to 2**63 - 1"),
    "another plant's truth": (["--set", 'truth="rlv"'], "key 'truth': \"rlv\" flies the RLV's"),
    "a formation truth for a 2-D plant": (["--set", 'truth="formation"'],
                                          "key 'truth': \"formation\" flies a chief"),
    "an unreachable MAVLink host": (["--mavlink", "udp:999.1.1.1:5"],
                                    "the host '999.1.1.1' is not an address"),
    "a scenario name that is a path": (["--set", 'scenario="../../x"'],
                                       "key 'scenario': expected a name"),
    "a run name that leaves runs/": (["--name", "../victim"], "--name '../victim': expected a name"),
    "an absolute run name": (["--name", "/tmp/x"], "--name '/tmp/x': expected a name"),
    "a value nested too deeply": (["--set", "Q=" + "[" * 3000 + "]" * 3000],
                                  "--set Q: the value is nested too deeply"),
    "a busy wait that never ends": (
        ["--set", 'faults=[{kind="cpu_overload", start_s=0.0, end_s=0.05, extra_us=1e12}]'],
        "key 'faults[0].extra_us': 1000000000000.0, expected a positive number of µs up to"),
    "a fault window past any run": (["--set", 'faults=[{kind="sensor_nan", start_s=1e300}]'],
                                    "key 'faults[0].start_s': 1e+300, expected seconds from 0"),
    "a log epoch past MCAP's range": (["--set", 'log_epoch="9999-12-31T23:59:59Z"'],
                                      "key 'log_epoch': expected a UTC date and time from 1970"),
    "truth_rate and truth_substeps together": (["--set", "truth_rate=1000",
                                                "--set", "truth_substeps=8"],
                                               "keys 'truth_rate' and 'truth_substeps' both given"),
}


@pytest.mark.parametrize("case", sorted(CONFIG_CASES))
def test_configuration_errors_name_the_value_and_exit_2(capsys, tmp_path, case):
    argv, expected = CONFIG_CASES[case]
    out = [] if "--name" in argv else ["--out-dir", str(tmp_path)]
    err = _error(capsys, "run", "benchmark2d", "--no-log", *out, *argv)
    assert expected in err, err


@pytest.mark.parametrize("flag, make, words", [
    ("--rrd", lambda d: d / "missing" / "x.rrd", "the folder"),
    ("--out", lambda d: d / ("x" * 300) / "run.mcap", "File name too long"),
    ("--out", lambda d: d, "not a writable file path"),
])
def test_bad_output_paths_are_refused_naming_their_flag(capsys, tmp_path, flag, make, words):
    path = make(tmp_path)
    err = _error(capsys, "run", "benchmark2d", "--set", "tf=0.1", "--out-dir",
                 str(tmp_path / "products"), flag, str(path))
    assert err.startswith(f"thetad: error: {flag} ") and words in err
    assert not (tmp_path / "missing").exists()              # nothing created for it


def test_a_symlink_in_place_of_a_product_is_never_written_through(capsys, tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    out = tmp_path / "run"
    out.mkdir()
    (out / "run.mcap").symlink_to(victim)
    err = _error(capsys, "run", "benchmark2d", "--set", "tf=0.1", "--out-dir", str(out))
    assert "a symbolic link" in err and victim.read_text() == "precious"
    (out / "run.mcap").unlink()
    (out / "gains.npz").symlink_to(victim)
    err = _error(capsys, "run", "benchmark2d", "--set", "tf=0.1", "--out-dir", str(out))
    assert "--out-dir" in err and "a symbolic link" in err and victim.read_text() == "precious"


@pytest.mark.parametrize("content, words", [
    (b'plant = "\xff\xfe"\n', "not UTF-8 text"),
    (b"x = " + b"[" * 5000 + b"]" * 5000 + b"\n", "nested too deeply"),
])
def test_a_scenario_file_that_is_not_toml_text_is_one_line(capsys, tmp_path, content, words):
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    assert words in _error(capsys, "run", str(path))


def test_an_empty_gain_table_file_is_one_line(capsys, tmp_path):
    empty = tmp_path / "zero.npz"
    empty.write_bytes(b"")
    assert "not a gain-table file" in _error(capsys, "run", "benchmark2d", "--gains", str(empty),
                                             "--out-dir", str(tmp_path))


def test_a_foreign_mcap_is_named_not_a_thetad_log(capsys, tmp_path):
    from mcap.writer import Writer

    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        channel = w.register_channel("/x", "json", w.register_schema("x", "jsonschema", b"{}"))
        w.add_message(channel, 0, b'{"a": 1}', 0)
        w.finish()
    for command in ("inspect", "verify"):
        assert "not a thetad run log" in _error(capsys, command, str(path))


def test_a_garbage_scheduler_address_is_one_line_before_anything(capsys, tmp_path):
    err = _error(capsys, "campaign", "benchmark2d", "--samples", "2", "--scheduler", "garbage",
                 "--out", str(tmp_path / "mc"))
    assert "--scheduler 'garbage': not a Dask scheduler address" in err
    assert not (tmp_path / "mc").exists()


def test_a_consensus_graph_without_spanning_tree_exits_2(capsys, tmp_path):
    err = _error(capsys, "run", "consensus", "--no-log", "--out-dir", str(tmp_path),
                 "--set", "consensus.adjacency=[[0,0,0],[0,0,0],[0,0,0]]",
                 "--set", "consensus.pinning=[1,0,0]")
    assert "no spanning tree rooted at the leader" in err and "'sat3', 'sat4'" in err


@pytest.mark.parametrize("body, text", [
    ("f", "raise RuntimeError('model blew up')"),
    ("A", "return np.zeros((3, 3))"),
])
def test_a_plant_file_that_raises_or_returns_wrong_shapes_exits_2(capsys, tmp_path, body, text):
    plant = tmp_path / "bad_plant.py"
    plant.write_text(f'''
import numpy as np
from fsw.plant import Plant

class Bad(Plant):
    name = "bad"
    state_names = ("a", "b")
    state_units = ("1", "1")
    control_names = ("u",)
    control_units = ("1",)
    defaults = {{"x0": [1.0, 0.0], "Q": [1.0, 1.0], "R": [1.0], "S_f": [1.0, 1.0], "tf": 1.0,
                "dt": 0.01}}

    def f(self, x):
        {text if body == "f" else "return np.array([x[1], -x[0]])"}

    def A(self, x):
        {text if body == "A" else "return np.array([[0.0, 1.0], [-1.0, 0.0]])"}

    def B(self, x):
        return np.array([[0.0], [1.0]])
''')
    err = _error(capsys, "run", str(plant), "--no-log", "--out-dir", str(tmp_path))
    assert ("model blew up" in err) if body == "f" else ("A(x) at x=[1.0, 0.0]: expected shape (2, 2), got (3, 3)" in err)


def test_an_orbit_below_the_surface_is_refused_before_the_run(capsys, tmp_path):
    err = _error(capsys, "run", "j2formation", "--no-log", "--out-dir", str(tmp_path), "--set",
                 "truth_params.chief={a_km=6000.0, e=0.001, i_deg=97.7, raan_deg=0.0, "
                 "argp_deg=0.0, f_deg=0.0}")
    assert "truth_params.chief" in err and "not above the Earth's surface" in err


# --- design time ----------------------------------------------------------------------------

def test_a_riccati_solution_that_overflows_is_refused(capsys, tmp_path):
    err = _error(capsys, "run", "benchmark2d", "--no-log", "--out-dir", str(tmp_path),
                 "--set", "S_f=[1e308,1e308]")
    assert "Riccati solution T0 is not finite" in err and "max |S_f| = 1e+308" in err


def test_a_riccati_equation_too_stiff_to_integrate_is_refused(monkeypatch):
    from fsw.gains import riccati

    monkeypatch.setattr(riccati, "DRE_MAX_EVALS", 50)
    a = np.array([[0.0, 1.0], [-1.0, 0.0]])
    with pytest.raises(DesignError, match="more than 50 evaluations"):
        riccati.integrate_backward_dre(a, np.eye(2), np.eye(2), np.eye(2) * 1e6,
                                       np.linspace(0.0, 10.0, 101))


# --- run time -------------------------------------------------------------------------------

def _run(tmp_path, name="benchmark2d", **overrides):
    return run_scenario(load_scenario(name, overrides), tmp_path / f"{name}.npz",
                        log_path=tmp_path / f"{name}.mcap")


def _inspect(capsys, path):
    capsys.readouterr()
    assert main(["inspect", str(path), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("kind, event", [("sensor_nan", "invalid_input"),
                                         ("sensor_dropout", "invalid_input"),
                                         ("sensor_stale", "stale_input")])
def test_bad_frames_are_held_counted_and_send_the_loop_to_safe(capsys, tmp_path, kind, event):
    res = _run(tmp_path, tf=1.0, faults=[{"kind": kind, "start_s": 0.2, "end_s": 0.5}])
    events = np.array(res.events)
    a = 201 if kind == "sensor_stale" else 200     # stale: the window's first frame is fresh
    assert np.all(np.isfinite(res.u))
    # the first 9 bad frames hold the last command; the 10th sends the loop to SAFE (zero command)
    assert list(events[a:a + 9]) == [event] * 9 and np.all(events[a + 9:500] == "mode_command")
    assert np.all(res.u[a:a + 9] == res.u[a - 1]) and np.all(res.u[a + 9:500] == 0)
    assert [c.new for c in res.mode_changes] == ["active", "safe", "active"]
    assert np.all(events[501:] == "none")                       # back to normal after it
    info = _inspect(capsys, tmp_path / "benchmark2d.mcap")
    assert info["events"][event] == 9 and info["events"]["mode_command"] >= 290
    assert [f["detail"] for f in info["fault_events"]] == [f"{kind} start", f"{kind} end"]


def test_a_sensor_bias_window_is_applied_and_logged(capsys, tmp_path):
    res = _run(tmp_path, tf=0.5, faults=[{"kind": "sensor_bias", "bias": [0.5, -1.0],
                                          "start_s": 0.1, "end_s": 0.2}])
    with_bias = np.array([m for m in _sensor_x(tmp_path)])
    truth = res.x[:-1]
    assert np.allclose(with_bias[100:200] - truth[100:200], [0.5, -1.0])
    assert np.allclose(with_bias[:100], truth[:100]) and np.allclose(with_bias[200:], truth[200:])
    assert res.faults[0]["cycles_affected"] == 100


def _sensor_x(tmp_path):
    from replay.log_reader import read_log

    log = read_log(tmp_path / "benchmark2d.mcap")
    return [list(m["x"].values()) for m in sorted(log.messages["/fsw/sensor"],
                                                  key=lambda m: m["cycle"])]


@pytest.mark.parametrize("kind", ["actuator_stuck", "actuator_lost"])
def test_actuator_faults_change_what_the_truth_integrates(tmp_path, kind):
    res = _run(tmp_path, tf=0.5, faults=[{"kind": kind, "start_s": 0.1, "end_s": 0.2}])
    applied, issued = res.u_applied, res.u
    expected = applied[99] if kind == "actuator_stuck" else np.zeros(2)
    assert np.all(applied[100:200] == expected)
    assert np.array_equal(applied[200:], issued[200:]) and np.array_equal(applied[:100], issued[:100])
    assert not np.array_equal(issued[100:200], applied[100:200])     # the law kept commanding


def test_cpu_overload_makes_slips_that_are_counted_and_logged(capsys, tmp_path):
    res = _run(tmp_path, tf=0.3, budget_us=500.0,
               faults=[{"kind": "cpu_overload", "start_s": 0.1, "end_s": 0.15, "extra_us": 800}])
    slow = res.step_ns[100:150]
    assert np.all(slow >= 800_000) and np.median(res.step_ns[:100]) < 500_000
    assert res.budget_counters.slips >= 50
    info = _inspect(capsys, tmp_path / "benchmark2d.mcap")
    assert info["timing"]["slips"] >= 50
    assert main(["verify", str(tmp_path / "benchmark2d.mcap")]) == 0    # decisions replayed


def test_a_law_producing_a_non_finite_command_holds_the_last_one(tmp_path, monkeypatch):
    from fsw.laws import thetad

    original = thetad.ThetaDLaw.step

    def poisoned(self, cycle, x, *args, **kwargs):
        out = original(self, cycle, x, *args, **kwargs)
        return out._replace(u=out.u * np.nan) if cycle == 50 else out

    monkeypatch.setattr(thetad.ThetaDLaw, "step", poisoned)
    # the law's step called from Python (its compiled twins, which a poisoned method does not
    # reach, meet a command that overflows: tests/test_compiled_tick.py)
    res = run_scenario(load_scenario("benchmark2d", {"tf": 0.1, "sdc_kernel": "numpy"}),
                       tmp_path / "g.npz")
    assert res.events[50] == "nonfinite_command" and np.array_equal(res.u[50], res.u[49])
    assert res.events.count("nonfinite_command") == 1 and np.all(np.isfinite(res.u))


@pytest.mark.parametrize("kernel", ["numba", "numpy"])
def test_a_discrete_law_recovers_from_a_non_finite_command_of_its_own(tmp_path, monkeypatch,
                                                                     kernel):
    """The discrete law predicts its sample point with its previous command: a NaN command of
    its own is held by the flight software and not used for the next prediction, so the next
    cycles are finite again (one nonfinite_command event)."""
    from fsw.laws import thetad_discrete

    original = thetad_discrete.DiscreteThetaDLaw._step

    def poisoned(self, cycle, *args, **kwargs):
        out = original(self, cycle, *args, **kwargs)
        return out._replace(u=out.u * np.nan) if cycle == 20 else out

    monkeypatch.setattr(thetad_discrete.DiscreteThetaDLaw, "_step", poisoned)
    res = run_scenario(load_scenario("benchmark2d", {"tf": 1.0, "dt": 0.02, "discrete": True,
                                                     "kernel": kernel}), tmp_path / "g.npz")
    assert res.events[20] == "nonfinite_command" and np.array_equal(res.u[20], res.u[19])
    assert res.events.count("nonfinite_command") == 1 and np.all(np.isfinite(res.u))


def test_an_overflowing_sample_point_falls_back_to_the_sample_start():
    from config.plan import settings_of
    from sim.engine.run import design_for

    sc = load_scenario("benchmark2d", {"discrete": True, "dt": 0.05})
    table = design_for(sc)
    from fsw.laws.factory import make_law

    law = make_law("thetad", sc.plant, table, settings_of(sc))
    law._point.commanded(np.array([1e300, -1e300]))     # a huge, finite previous command
    step = law.step(3, np.array([0.5, 1e150]))
    assert step.u.shape == (2,)                           # no exception from the exponential


def test_the_rlv_hitting_the_ground_before_x_final_ends_the_run(tmp_path):
    res = _run(tmp_path, "rlv", faults=[{"kind": "sensor_bias", "bias": [0, 0, 20, 0]}])
    td = res.outcome["touchdown"]
    assert not td["ok"] and not td["reached_x_final"]
    assert "left the envelope" in td["envelope_exit"] and td["h_ft"] < -1.0
    assert td["downrange_ft"] < 20000.0


def test_the_rlv_pitching_through_vertical_ends_the_run(tmp_path):
    res = _run(tmp_path, "rlv", faults=[{"kind": "actuator_stuck", "start_s": 5.0}])
    td = res.outcome["touchdown"]
    assert not td["ok"] and "gamma = -90" in td["envelope_exit"]
    assert abs(td["gamma_deg"]) >= 90.0 and res.u.shape[0] < 3169


def test_an_orbit_that_falls_below_the_surface_ends_the_run():
    from fsw.orbital import RE_KM
    from sim.truth.formation import FormationTruth

    r = np.array([RE_KM + 1.0, 0.0, 0.0])
    v = np.array([-2.0, 7.0, 0.0])                       # diving: below the surface within 1 s
    far = np.array([7000.0, 0.0, 0.0]), np.array([0.0, 7.5, 0.0])
    truth = FormationTruth(r, v, *far, 100.0, 4, np.eye(6), np.eye(3), lambda t: np.zeros(6))
    truth.propagate(np.zeros(3), 1_000_000_000)
    assert truth.done and "chief is at |r|" in truth.envelope_exit
    assert truth.outcome()["envelope_exit"] == truth.envelope_exit


# --- the campaign -------------------------------------------------------------------------

def test_a_small_campaign_gives_one_row_per_pair_with_its_degradation():
    from sim.studies.fault_campaign import run_campaign

    rows = run_campaign(["benchmark2d"], ["none", "sensor_dropout", "cpu_overload"])
    assert [(r["scenario"], r["fault"]) for r in rows] == [
        ("benchmark2d", "none"), ("benchmark2d", "sensor_dropout"), ("benchmark2d", "cpu_overload")]
    assert all(r["accepted"] for r in rows)
    # the fault's own effect; budget slips (wall-clock, "slips N" / ", slips N" at the end)
    # depend on how busy the machine is, and are the cpu_overload row's business
    assert re.fullmatch(r"-|slips \d+", rows[0]["degradation"]), rows[0]["degradation"]
    assert rows[1]["degradation"].split(", slips ")[0] == "invalid_input 9, mode_command 391"
    assert rows[2]["degradation"].startswith("slips ")


# --- user plants: read-only arguments, their own errors, their own output ------------------

PLANT = """
import numpy as np
from fsw.plant import DeclaredSplit, Plant

class P(Plant, DeclaredSplit):
    name = "user"
    state_names = {names}
    state_units = ("1", "1")
    control_names = ("u",)
    control_units = ("1",)
    defaults = {{"x0": [1.0, -1.0], "Q": [1.0, 1.0], "R": [1.0], "S_f": [1.0, 1.0], "tf": 1.0,
                "dt": 0.01}}

    def f(self, x):
        return np.array([x[1], -x[0] + {gain} * x[1] ** 5])

    def A(self, x):
        return np.array([[0.0, 1.0], [-1.0, {gain} * x[1] ** 4]])

    def B(self, x):
{b_body}
        return np.array([[0.0], [1.0]])

    def A0(self):
{a0_body}
        return None
"""


def _plant_file(tmp_path, b_body="        pass", a0_body="        pass", gain=0.1,
                names='("a", "b")'):
    path = tmp_path / "user_plant.py"
    path.write_text(PLANT.format(b_body=b_body, a0_body=a0_body, gain=gain, names=names))
    return str(path)


def test_a_plant_writing_into_its_argument_is_named_not_flown(capsys, tmp_path):
    """B(x) that zeroes x[0] used to change the truth (cost 8.7e-07 against 4.97, exit 0)."""
    plant = _plant_file(tmp_path, b_body="        x[0] = 0.0")
    err = _error(capsys, "run", plant, "--out-dir", str(tmp_path / "run"))
    assert "plant 'user': B(x=" in err and "must not write into its argument" in err


def test_a_plant_raising_mid_run_is_one_line_and_its_log_says_aborted(capsys, tmp_path):
    from replay.log_reader import read_log

    plant = _plant_file(tmp_path, b_body="        if abs(x[0]) < 0.5:\n"
                                         "            raise RuntimeError('out of my range')")
    err = _error(capsys, "run", plant, "--out-dir", str(tmp_path / "run"))
    assert "raised RuntimeError: out of my range" in err
    log = read_log(tmp_path / "run" / "run.mcap")
    assert log.ending["status"] == "aborted" and "out of my range" in log.ending["reason"]
    assert 0 < int(log.ending["cycles"]) < 100


@pytest.mark.parametrize("a0_body, names, words", [
    ("        raise ValueError('no split here')", '("a", "b")', "A0() raised ValueError"),
    ("        pass", '("a", "a")', "state_names repeats ['a']"),
])
def test_plant_definitions_that_fail_at_load_are_one_line(capsys, tmp_path, a0_body, names,
                                                          words):
    plant = _plant_file(tmp_path, a0_body=a0_body, names=names)
    assert words in _error(capsys, "run", plant, "--out-dir", str(tmp_path / "run"))


def test_a_truth_that_diverges_is_an_abort_naming_the_cycle(capsys, tmp_path):
    """A truth driven to overflow used to end with exit 0 and a null cost."""
    from replay.log_reader import read_log
    from sim.app.main import EXIT_RUN_ABORTED

    plant = _plant_file(tmp_path, gain=10.0)
    argv = ["run", plant, "--set", "x0=[1.0, -3.0]", "--out-dir", str(tmp_path / "run")]
    with np.errstate(all="ignore"):
        assert main(argv) == EXIT_RUN_ABORTED
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert re.search(r"the truth diverged: state is not finite from cycle \d+", err)
    assert read_log(tmp_path / "run" / "run.mcap").ending["status"] == "aborted"


def test_a_plant_that_prints_does_not_break_the_json_object(capsys, tmp_path):
    plant = _plant_file(tmp_path, b_body="        print('hello from B')")
    assert main(["run", plant, "--set", "tf=0.1", "--json", "--out-dir", str(tmp_path / "r")]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["scenario"] == "user_plant" and "hello from B" in err


def test_truth_substeps_a_scenarios_truth_rate_would_override_is_refused(capsys, tmp_path):
    """The RLV's own truth_rate decides its steps: a --set truth_substeps used to be ignored
    without a word."""
    err = _error(capsys, "run", "rlv", "--set", "truth_substeps=8", "--no-log",
                 "--out-dir", str(tmp_path))
    assert "rlv.toml sets truth_rate = 1000.0 Hz" in err and "truth_rate=0" in err


def test_a_log_whose_run_config_is_not_json_is_one_line(capsys, tmp_path):
    from tests.test_log_trust import _rewritten

    src = tmp_path / "run.mcap"
    run_scenario(load_scenario("benchmark2d", {"tf": 0.1}), tmp_path / "g.npz", log_path=src,
                 log_writer="inline")
    bad = _rewritten(src, tmp_path / "bad.mcap", metadata=lambda name, rec: {
        **rec, "config": "{not json"} if name == "run" else rec)
    for command in ("inspect", "verify"):
        assert "run metadata 'config' is not a JSON object" in _error(capsys, command, str(bad))


def test_a_table_write_that_fails_leaves_no_tmp_file(tmp_path, monkeypatch):
    from fsw.gains import table as gain_table
    from sim.engine.run import design_for

    table = design_for(load_scenario("benchmark2d", {"tf": 0.1}))

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(np, "savez", full_disk)
    with pytest.raises(OSError):
        gain_table.save(table, tmp_path / "g.npz")
    assert list(tmp_path.iterdir()) == []


def test_a_diverging_campaign_case_is_a_row_not_an_abort(tmp_path):
    from sim.studies.campaign import CampaignSpec, run_campaign

    plant = _plant_file(tmp_path, gain=10.0)
    spec = CampaignSpec(plant, 2, 1, ["x0[1]=uniform(-3.1,-2.9)"], {"tf": 0.5})
    with np.errstate(all="ignore"):
        rows = run_campaign(spec)
    assert all(not r["accepted"] and r["error"].startswith("TruthDiverged") for r in rows)

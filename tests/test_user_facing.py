"""What a user meets at the command line: one-line errors, real help, ``python -m thetad``,
and logs cut short through verify."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sim.app.main import EXIT_BAD_INPUT, EXIT_LOG_DAMAGED, main

GOLDEN = Path(__file__).parent / "data" / "golden"


@pytest.mark.parametrize("argv, fragment", [
    (["run", "benchmark2d", "--controller", "lqr"], "argument --controller: invalid choice: 'lqr'"),
    (["run"], "the following arguments are required: scenario"),
    (["frobnicate"], "invalid choice: 'frobnicate'"),
    (["run", "benchmark2d", "--rate", "fast"], "argument --rate: invalid float value: 'fast'"),
])
def test_a_refused_option_is_one_line_and_exit_2(argv, fragment, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and fragment in err and "--help" in err


def test_help_says_what_thetad_is_and_python_m_thetad_runs_it():
    proc = subprocess.run([sys.executable, "-m", "thetad", "--help"], capture_output=True,
                          text=True, timeout=60, cwd=Path(__file__).parents[1])
    assert proc.returncode == 0
    assert "finite-time θ-D suboptimal control" in proc.stdout and "exit codes:" in proc.stdout
    assert "``" not in proc.stdout


def test_a_file_that_is_not_a_gain_table_is_named_as_such(tmp_path, capsys):
    notes = tmp_path / "notes.txt"
    notes.write_text("not a table\n")
    assert main(["run", "benchmark2d", "--gains", str(notes), "--no-log"]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "not a gain-table file" in err and "pickle" not in err


def test_verify_never_reports_plain_success_on_a_cut_log(tmp_path, capsys):
    whole = (GOLDEN / "benchmark2d.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole[: int(len(whole) * 0.75)])      # past the gain table, mid-messages
    assert main(["verify", str(cut)]) == EXIT_LOG_DAMAGED
    out = capsys.readouterr().out
    assert "bit for bit" in out and "INCOMPLETE log" in out and "cut short" in out
    early = tmp_path / "early.mcap"
    early.write_bytes(whole[:20_000])                      # inside the gain table
    assert main(["verify", str(early)]) == EXIT_LOG_DAMAGED
    err = capsys.readouterr().err
    assert "cut before its gain table" in err and "no gain table attached" not in err


WRONG_PLANT = '''
import numpy as np
from fsw.plant import Plant


class Wrong(Plant):
    """A(x) x = [x1 + x2, x2] but f(x) = [x1, x2]: not a factorization of f."""

    name = "wrong"
    state_names = ("x1", "x2")
    state_units = ("1", "1")
    control_names = ("u",)
    control_units = ("1",)
    defaults = {"x0": [1.0, 0.5], "Q": [1.0, 1.0], "R": [1.0], "S_f": [1.0, 1.0],
                "tf": 1.0, "dt": 0.01}

    def f(self, x):
        return np.array([x[0], x[1]])

    def A(self, x):
        return np.array([[1.0, 1.0], [0.0, 1.0]])

    def B(self, x):
        return np.array([[0.0], [1.0]])
'''


def test_a_plant_whose_factorization_is_wrong_is_refused_at_design(tmp_path, capsys):
    plant = tmp_path / "wrong.py"
    plant.write_text(WRONG_PLANT)
    assert main(["run", str(plant), "--no-log", "--out-dir", str(tmp_path)]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "A(x)·x differs from f(x) by" in err and "factorization_tol" in err
    assert len(err.strip().splitlines()) == 1
    # a known residual is accepted when the scenario says so
    assert main(["run", str(plant), "--no-log", "--out-dir", str(tmp_path), "--json",
                 "--set", "factorization_tol=1.0"]) == 0


@pytest.mark.parametrize("scenario", ["benchmark2d", "rlv", "rlv5", "consensus", "j2formation",
                                      "scenarios/van_der_pol.py"])
def test_every_built_in_plant_passes_the_factorization_check(scenario):
    from config.scenario import load_scenario
    from fsw.plant import check_factorization
    from config.plan import plan_of
    from sim.engine.boot import initial_state

    sc = load_scenario(scenario)
    assert check_factorization(sc.plant, initial_state(plan_of(sc)), 1e-12) < 1e-12


def test_the_human_summary_names_its_products_units_and_drops(tmp_path, capsys):
    assert main(["run", "rlv", "--set", "t_max=1.0", "--out-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "X_f = 20000 ft, a gain row every 20 ft" in out and "tf = 20000 s" not in out
    assert str(tmp_path / "gains.npz") in out and str(tmp_path / "run.mcap") in out
    assert "{" not in out and "None" not in out                 # no Python reprs
    assert main(["run", "benchmark2d", "--set", "tf=0.05", "--no-log", "--out-dir", str(tmp_path),
                 "--rerun-connect", "rerun+http://127.0.0.1:9/proxy"]) == 0
    out = capsys.readouterr().out
    assert "WARNING" in out and "unreachable" in out and "dropped 50 of 50 rows" in out


def test_each_run_has_its_own_folder_and_recording_id(tmp_path, monkeypatch, capsys):
    from config.assembly import config_id, config_json, default_out_dir
    from config.scenario import load_scenario
    from replay.log_reader import read_log
    from replay.rerun_replay import recording_id

    theta = load_scenario("benchmark2d", {"tf": 0.1})
    fsdre = load_scenario("benchmark2d", {"tf": 0.1, "controller": "fsdre"})
    other = load_scenario("benchmark2d", {"tf": 0.2})
    dirs = {default_out_dir(s) for s in (theta, fsdre, other)}
    assert len(dirs) == 3 and default_out_dir(theta, "mine") == Path("runs") / "mine"
    assert config_id(config_json(theta)) != config_id(config_json(fsdre))
    monkeypatch.chdir(tmp_path)
    assert main(["run", "benchmark2d", "--set", "tf=0.1"]) == 0
    capsys.readouterr()
    (log,) = (tmp_path / "runs").glob("benchmark2d-thetad-*/run.mcap")
    assert recording_id(read_log(log)) == config_id(config_json(theta))    # replay = live id


def test_plots_have_one_axis_per_signal_with_units_and_overlay_runs(tmp_path, capsys):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from replay.log_reader import read_log
    from replay.plots import states_commands_figure
    from tests.conftest import rlv_logs_of_both_laws

    logs = [read_log(p) for p in rlv_logs_of_both_laws(tmp_path, capsys, 5.0)]
    fig = states_commands_figure(logs, plt)
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert labels == ["v [ft/s]", "gamma [rad]", "h [ft]", "X [ft]", "alpha [rad]",
                      "alpha_rate [rad/s]"]
    assert all(len(ax.lines) == 2 for ax in fig.axes)        # θ-D and FSDRE on the same axes
    assert fig.axes[-1].get_xlabel() == "simulation time [s]"
    plt.close(fig)
    # a log cut short plots what it holds, aligned by cycle, and says it is incomplete
    whole = (tmp_path / "thetad" / "run.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole[: len(whole) - 40_000])          # the summary and the last chunks
    assert main(["plot", str(cut), "--out", str(tmp_path / "figs")]) == EXIT_LOG_DAMAGED
    assert "INCOMPLETE log" in capsys.readouterr().err
    assert (tmp_path / "figs" / "0_rlv_thetad_states_commands.png").stat().st_size > 10_000
    assert main(["compare", str(tmp_path / "thetad" / "run.mcap"),
                 str(tmp_path / "fsdre" / "run.mcap")]) == 0
    assert "thetad/run.mcap" in capsys.readouterr().out


def test_every_positional_argument_has_help():
    from sim.app.parser import build_parser

    parser = build_parser()
    (commands,) = [a for a in parser._actions if isinstance(a.choices, dict)]
    missing = [(name, a.dest) for name, sub in commands.choices.items()
               for a in sub._actions if not a.option_strings and not a.help]
    assert missing == []


def test_a_plant_error_comes_without_a_numpy_warning_first(tmp_path, capsys):
    plant = tmp_path / "nan.py"
    plant.write_text(WRONG_PLANT.replace("return np.array([x[0], x[1]])",
                                         "return np.array([x[0] / (x[1] - 0.5), x[1]])"))
    assert main(["run", str(plant), "--no-log", "--out-dir", str(tmp_path)]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "RuntimeWarning" not in err and "non-finite entry" in err


@pytest.mark.parametrize("scenario", ["benchmark2d", "rlv", "rlv5", "j2formation"])
def test_the_shipped_foxglove_layouts_plot_only_what_the_logs_hold(scenario):
    """Each shipped layout is the one made from that scenario's log, and every series it plots
    resolves to a number in the log's messages; log times start at the scenario's epoch."""
    import json
    import re
    from importlib import resources

    from replay.foxglove import layout_of
    from replay.log_reader import read_log
    from telemetry.foxglove_layout import referenced_topics_and_fields

    log = read_log(GOLDEN / f"{scenario}.mcap")
    shipped = json.loads((resources.files("telemetry") / "layouts" / f"{scenario}.json")
                         .read_text())
    assert shipped == layout_of(log)
    for topic, field in referenced_topics_and_fields(shipped):
        value = log.messages[topic][0]
        for part in re.findall(r"[^.\[\]]+|\[\d+\]", field):
            value = value[int(part[1:-1])] if part.startswith("[") else value[part]
        assert isinstance(value, (int, float)), (topic, field)


def test_log_times_start_at_the_scenario_epoch(tmp_path, capsys):
    from mcap.reader import make_reader

    log = tmp_path / "run.mcap"
    assert main(["run", "benchmark2d", "--set", "tf=0.01", "--out", str(log),
                 "--set", 'log_epoch="2030-06-01T00:00:00Z"', "--out-dir", str(tmp_path)]) == 0
    with open(log, "rb") as fh:
        first = min(m.log_time for _, _, m in make_reader(fh).iter_messages())
    assert first == 1906502400 * 10**9                 # 2030-06-01T00:00:00Z
    assert main(["verify", str(log)]) == 0             # the flight data are unchanged


def _logs(tmp_path, capsys, scenario, variants):
    from replay.log_reader import read_log

    logs = []
    for i, extra in enumerate(variants):
        out = tmp_path / f"{scenario}{i}"
        assert main(["run", scenario, *extra, "--out-dir", str(out)]) == 0
        logs.append(read_log(out / "run.mcap"))
    capsys.readouterr()
    return logs


def test_the_seed_figure_sets_put_cases_side_by_side_with_both_laws(tmp_path, capsys):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from replay.figure_sets import benchmark2d_cases, cases, j2_position_error

    logs = _logs(tmp_path, capsys, "benchmark2d", [
        ["--set", "tf=0.2"], ["--set", "tf=0.2", "--controller", "fsdre"],
        ["--set", "tf=0.2", "--set", "x0=[10,10]"],
        ["--set", "tf=0.2", "--set", "x0=[10,10]", "--controller", "fsdre"]])
    grouped = cases(logs)
    assert [title for title, _ in grouped] == ["x0 = [1.0, -1.0]", "x0 = [10, 10]"]
    assert [[lg.run["controller"] for lg in members] for _, members in grouped] == [
        ["thetad", "fsdre"]] * 2
    fig = benchmark2d_cases(logs, plt)
    grid = np.array(fig.axes).reshape(4, 2)
    assert [ax.get_ylabel() for ax in grid[:, 0]] == ["x1", "x2", "u1", "u2"]
    assert [ax.get_title() for ax in grid[0]] == ["x0 = [1.0, -1.0]", "x0 = [10, 10]"]
    assert all(len(ax.lines) == 2 for ax in fig.axes)           # θ-D and FSDRE on each axis
    assert grid[0, 1].lines[0].get_ydata()[0] == 10.0           # Case III starts at x0
    plt.close(fig)

    j2 = _logs(tmp_path, capsys, "j2formation", [
        ["--set", 'horizon="0.05T"'], ["--set", 'horizon="0.05T"', "--controller", "fsdre"],
        ["--set", 'horizon="0.1T"']])
    fig = j2_position_error(j2, plt)
    assert [ax.get_title().split(",")[0] for ax in fig.axes] == ["horizon = 0.05T",
                                                                 "horizon = 0.1T"]
    assert [len(ax.lines) for ax in fig.axes] == [2, 1]
    ax = fig.axes[1]
    assert ax.get_yscale() == "log" and ax.get_ylabel() == "position error ‖ρ − ρ_d‖ [m]"
    final = j2[2].messages["/sim/outcome"][0]["summary"]["tracking"]
    t, err = ax.lines[0].get_data()
    assert t[-1] == final["t_s"] and err[-1] == final["position_error_m"]   # the truth's at tf
    assert 1e3 < err[0] < 1e5                                   # the initial offset, m
    plt.close(fig)
    # `thetad plot` writes both sets from the same logs
    paths = [str(lg.path) for lg in logs + j2]
    assert main(["plot", *paths, "--out", str(tmp_path / "figs")]) == 0
    for name in ("seed_benchmark2d_cases.png", "seed_j2formation_position_error.png"):
        assert (tmp_path / "figs" / name).stat().st_size > 20_000


def test_the_rlv_gain_grid_is_named_in_feet_not_nanoseconds(tmp_path, capsys):
    gains = tmp_path / "g.npz"
    assert main(["design", "rlv", "--out", str(gains)]) == 0
    assert "1000 cycles over X = 0 … 20000 ft, step 20 ft" in capsys.readouterr().out
    assert main(["run", "rlv", "--set", "t_max=1.0", "--gains", str(gains),
                 "--out-dir", str(tmp_path / "r")]) == 0
    capsys.readouterr()
    assert main(["inspect", str(tmp_path / "r" / "run.mcap"), "--json"]) == 0
    grid = json.loads(capsys.readouterr().out)["gain_table"]["grid"]
    assert grid == {"variable": "X", "unit": "ft", "step": 20.0, "end": 20000.0, "cycles": 1000}
    assert main(["inspect", str(tmp_path / "r" / "run.mcap")]) == 0
    assert "grid X = 0 … 20000 ft, step 20 ft" in capsys.readouterr().out


def test_the_summary_names_commands_budgets_and_faults_in_their_units(tmp_path, capsys):
    """Commands with their names and units, a budget in the unit that reads (J2's 10 s, not
    1e+07 us), a fault row for every planned fault, one that never fires said so."""
    faults = ('faults=[{kind="sensor_dropout", start_s=10, end_s=12}, '
              '{kind="sensor_nan", start_s=500, end_s=600}]')
    assert main(["run", "rlv", "--no-log", "--out-dir", str(tmp_path), "--set", faults]) == 0
    out = capsys.readouterr().out
    assert "alpha_rate = " in out and " rad/s" in out and "budget     │ 20 ms:" in out
    assert "sensor_dropout 10 s to 12 s: 100 cycles" in out
    assert "never active: its window lies outside the run" in out
    table = [line for line in out.splitlines() if ": " not in line[:20]]   # (paths below it)
    assert table and all(len(line) <= 80 for line in table)


def test_scenarios_lists_each_with_what_it_is(capsys):
    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 5 and all(len(line.split(maxsplit=1)) == 2 for line in lines)
    assert lines[0].startswith("benchmark2d") and "Seed 2.4" in lines[0]


def test_a_spike_gets_a_symlog_axis_and_differences_one_axis_per_signal(tmp_path, capsys):
    """The RLV's α̇ spike at the pull-up used to flatten its panel; compare's state-difference
    axis mixed ft, ft/s and rad."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from replay.plots import scale_for_spikes

    fig, (calm, spiky) = plt.subplots(2)
    t = np.linspace(0, 1, 500)
    scale_for_spikes(calm, np.sin(6 * t))
    scale_for_spikes(spiky, np.where(t > 0.99, 50.0, 0.01 * np.sin(6 * t)))
    assert calm.get_yscale() == "linear" and spiky.get_yscale() == "symlog"
    plt.close(fig)
    logs = []
    for law in ("thetad", "fsdre"):
        path = tmp_path / f"{law}.mcap"
        assert main(["run", "benchmark2d", "--set", "tf=0.5", "--controller", law,
                     "--out", str(path), "--out-dir", str(tmp_path / law)]) == 0
        logs.append(str(path))
    capsys.readouterr()
    assert main(["plot", *logs, "--out", str(tmp_path / "figs")]) == 0
    from PIL import Image

    _, height = Image.open(tmp_path / "figs" / "diff_1_vs_0.png").size
    assert height == round(100 * (1.5 * 4 + 1))   # u1, u2, x1, x2: four axes (it was two, 600)

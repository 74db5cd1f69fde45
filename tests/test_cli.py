"""The command line: the JSON summary contract, plant files, and bad input (exit code 2)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from sim.app.main import main

REPO = Path(__file__).resolve().parents[1]


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_json_summary_has_the_public_keys(capsys, tmp_path):
    code, out, _ = _run(capsys, "run", "benchmark2d", "--json", "--set", "tf=0.2",
                        "--out-dir", str(tmp_path))
    assert code == 0
    summary = json.loads(out)               # exactly one JSON object on stdout
    for key in ("scenario", "controller", "n_terms", "cycles", "dt", "cost", "final_state",
                "u0", "u_max_abs", "timing"):
        assert key in summary, key
    assert summary["scenario"] == "benchmark2d" and summary["controller"] == "thetad"
    assert summary["cycles"] == 200 and summary["dt"] == 0.001
    assert set(summary["final_state"]) == {"x1", "x2"}
    assert len(summary["u0"]) == 2 and len(summary["u_max_abs"]) == 2
    assert set(summary["timing"]) >= {"median_us", "p99_us", "max_us"}
    assert (tmp_path / "gains.npz").is_file()


def test_set_values_are_toml_and_the_switch_changes_the_law(capsys, tmp_path):
    code, out, _ = _run(capsys, "run", "benchmark2d", "--json", "--controller", "fsdre",
                        "--set", "x0=[0.5, 0.5]", "--set", "n_terms=5", "--set", "theta=0.5",
                        "--set", "d_terms=true", "--set", "tf=0.1", "--out-dir", str(tmp_path))
    assert code == 0
    summary = json.loads(out)
    assert summary["controller"] == "fsdre"
    assert summary["config"]["x0"] == [0.5, 0.5] and summary["config"]["theta"] == 0.5


def test_text_summary_is_readable(capsys, tmp_path):
    code, out, _ = _run(capsys, "run", "benchmark2d", "--set", "tf=0.1", "--out-dir", str(tmp_path))
    assert code == 0 and "cost J" in out and "step time" in out


def test_a_plant_file_runs(capsys, tmp_path):
    code, out, _ = _run(capsys, "run", str(REPO / "scenarios" / "van_der_pol.py"), "--json",
                        "--set", "plant_params.mu=0.5", "--out-dir", str(tmp_path))
    assert code == 0
    summary = json.loads(out)
    assert summary["scenario"] == "van_der_pol"
    assert abs(summary["final_state"]["position"]) < 0.05


@pytest.mark.parametrize("argv, fragment", [
    (["--set", "n_terms=0"], "n_terms"),
    (["--set", "nterms=3"], "unknown key 'nterms' (did you mean 'n_terms'?)"),
    (["--set", "x0=[1,2,3]"], "x0"),
    (["--set", "Q=[[1,2],[0,1]]"], "not symmetric"),
    (["--set", "Q=[-1,1]"], "not positive semidefinite"),
    (["--set", "R=[0,1]"], "'R': not positive definite"),
    (["--set", "dt=0.0007"], "does not divide"),
    (["--set", "tf=-1"], "tf"),
    (["--set", "guard=maybe"], "guard"),
    (["--set", "x0=[1,"], "not valid TOML"),
    (["--set", "plant_params.mass=2"], "unknown parameter"),
])
def test_bad_input_is_one_line_naming_it_with_exit_2(capsys, tmp_path, argv, fragment):
    code, out, err = _run(capsys, "run", "benchmark2d", *argv, "--out-dir", str(tmp_path))
    assert code == 2
    assert out == ""
    assert err.count("\n") == 1 and fragment in err, err


def test_unknown_scenario_and_bad_plant_files(capsys, tmp_path):
    code, _, err = _run(capsys, "run", "benchmark2", "--out-dir", str(tmp_path))
    assert code == 2 and "did you mean 'benchmark2d'" in err
    raising = tmp_path / "raising.py"
    raising.write_text("raise RuntimeError('boom')\n")
    code, _, err = _run(capsys, "run", str(raising), "--out-dir", str(tmp_path))
    assert code == 2 and "boom" in err
    wrong = tmp_path / "wrong_shape.py"
    wrong.write_text(
        "import numpy as np\nfrom fsw.plant import Plant\n"
        "class W(Plant):\n"
        "    name='w'; state_names=('a','b'); state_units=('1','1')\n"
        "    control_names=('u',); control_units=('1',)\n"
        "    defaults={'x0':[1.0,0.0],'Q':1.0,'R':1.0,'S_f':1.0,'tf':1.0,'dt':0.1}\n"
        "    def f(self, x): return -x\n"
        "    def A(self, x): return -np.eye(3)\n"
        "    def B(self, x): return np.array([[0.0],[1.0]])\n")
    code, _, err = _run(capsys, "run", str(wrong), "--out-dir", str(tmp_path))
    assert code == 2 and "A(x)" in err and "expected shape (2, 2)" in err


def test_console_script_entry_point(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "sim.app.main", "scenarios"], capture_output=True,
                          text=True, cwd=tmp_path, check=False)
    assert proc.returncode == 0 and "benchmark2d" in proc.stdout.split()


def test_rate_and_budget_flags_reach_the_summary(capsys, tmp_path):
    code, out, _ = _run(capsys, "run", "benchmark2d", "--json", "--rate", "500", "--budget-us",
                        "0.001", "--set", "tf=0.1", "--out-dir", str(tmp_path))
    assert code == 0
    summary = json.loads(out)
    assert summary["dt"] == 0.002 and summary["cycles"] == 50
    timing = summary["timing"]
    assert timing["budget_us"] == 0.001
    # a 1 ns budget cannot be met: every cycle slips, and the anytime policy drops T1, T2
    assert timing["slips"] == 50 and timing["degraded_cycles"] == 50
    assert summary["terms_evaluated_max"] == 1


@pytest.mark.parametrize("argv, fragment", [(["--rate", "300"], "not a whole number"),
                                            (["--rate", "0"], "positive rate"),
                                            (["--budget-us", "-5"], "--budget-us")])
def test_bad_rate_or_budget_exit_2(capsys, tmp_path, argv, fragment):
    code, _, err = _run(capsys, "run", "benchmark2d", *argv, "--out-dir", str(tmp_path))
    assert code == 2 and fragment in err


def test_realtime_json_reports_lateness_and_jitter(capsys, tmp_path):
    code, out, err = _run(capsys, "run", "benchmark2d", "--json", "--pacing", "realtime",
                          "--accel", "10", "--set", "tf=0.5", "--out-dir", str(tmp_path))
    assert code == 0 and err == ""                     # no progress bar with --json
    timing = json.loads(out)["timing"]
    assert timing["pacing"] == "realtime"
    assert isinstance(timing["late_cycles"], int) and timing["jitter_p99_us"] >= 0.0


def test_slow_budget_events_reach_the_json(capsys, tmp_path):
    code, out, _ = _run(capsys, "run", "benchmark2d", "--json", "--budget-us", "0.001",
                        "--set", "tf=0.3", "--out-dir", str(tmp_path))
    summary = json.loads(out)
    kinds = {e["kind"] for e in summary["budget_events"]}
    assert kinds == {"slip", "degraded"}
    slips = [e for e in summary["budget_events"] if e["kind"] == "slip"]
    assert [e["cycle"] for e in slips] == [0, 100, 200]      # throttled: one per 100 cycles
    assert slips[1]["suppressed"] == 99


def test_the_progress_bar_draws_from_the_callers_thread_only():
    """No refresh thread in the flight process: it would preempt the control step."""
    import threading

    from sim.app.progress import LazyProgress

    before = threading.active_count()
    bar = LazyProgress("run", after_s=0.0)
    try:
        for done in range(0, 101, 10):
            bar(done, 100)
        assert bar._progress is not None and threading.active_count() == before
    finally:
        bar.close()


def test_a_run_and_help_load_only_what_they_use(tmp_path):
    """`thetad --help` loads none of numpy and the laws; a 2-D run loads neither the log reader
    (mcap's), the campaign's modules nor the other scenarios' truth models (each costs the
    main job's start-up tens of milliseconds)."""
    probe = ("import sys\nfrom sim.app.main import main\n"
             "try:\n    main(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
             "print(' '.join(sorted(sys.modules)), file=sys.stderr)\n")

    def loaded(*argv):
        proc = subprocess.run([sys.executable, "-c", probe, *argv], cwd=REPO, text=True,
                              capture_output=True, timeout=300)
        return set(proc.stderr.split("\n")[-2].split())

    helped = loaded("--help")
    assert "sim.app.main" in helped and not {"numpy", "numba", "fsw.laws.thetad"} & helped
    ran = loaded("run", "benchmark2d", "--no-log", "--set", "tf=0.05", "--out-dir", str(tmp_path))
    assert {"numpy", "sim.truth.plant_truth", "fsw.laws.thetad"} <= ran
    assert not {"replay.log_reader", "mcap.reader", "sim.studies.campaign", "sim.truth.formation",
                "sim.truth.rlv"} & ran

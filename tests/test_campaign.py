"""Monte Carlo campaigns: dispersions, per-case seeds, determinism across workers, the batched
fast path, the summary, the products and re-running one case."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from fsw.errors import ConfigError
from sim.studies.campaign import (CampaignSpec, case_inputs, parse_dispersion, run_campaign,
                          summarize_campaign)
from sim.app.main import EXIT_BAD_INPUT, main

DISPERSE = ["x0[0]=uniform(0.5,1.5)", "x0[1]=normal(-1,0.2,-1.3,-0.7)"]
SHORT = {"tf": 0.3}


def _spec(samples=6, seed=5, **kw):
    return CampaignSpec("benchmark2d", samples, seed, DISPERSE, dict(SHORT), **kw)


def test_dispersions_parse_and_draw_within_bounds():
    d = parse_dispersion("x0[1]=normal(-1,0.2,-1.3,-0.7)", {})
    rng = np.random.default_rng(0)
    draws = np.array([d.draw(rng) for _ in range(2000)])
    assert draws.min() >= -1.3 and draws.max() <= -0.7 and abs(draws.mean() + 1) < 0.02
    u = parse_dispersion("h0=uniform(9000,11000)", {"h0": {"key": "x0", "index": 2}})
    assert u.axis.key == "x0" and u.axis.index == 2 and u.params == (9000.0, 11000.0)


@pytest.mark.parametrize("bad", ["x0[0]", "x0[0]=beta(1,2)", "x0[0]=uniform(2,1)",
                                 "x0[0]=normal(0)", "x0[0]=normal(0,-1)", "x0[0]=uniform(a,b)",
                                 "x0[0]=normal(0,1,2,1)", "=uniform(0,1)"])
def test_bad_dispersions_are_named(bad):
    with pytest.raises(ConfigError, match="--disperse"):
        parse_dispersion(bad, {})


def test_each_case_has_its_own_seed_independent_of_the_others():
    d = [parse_dispersion(t, {}) for t in DISPERSE]
    assert case_inputs(d, 5, 3) == case_inputs(d, 5, 3)
    assert case_inputs(d, 5, 3) != case_inputs(d, 5, 4) != case_inputs(d, 6, 4)


def test_the_summary_matches_a_direct_computation():
    spec = _spec(samples=8)
    rows = run_campaign(spec)
    summary = summarize_campaign(spec, rows)
    norms = np.array([r["final_norm"] for r in rows])
    assert summary["accepted"] == int(np.sum(norms <= 0.1)) == sum(r["accepted"] for r in rows)
    assert summary["success_rate"] == pytest.approx(np.mean(norms <= 0.1))
    assert summary["failed_cases"] == [r["case"] for r in rows if r["final_norm"] > 0.1]
    for key in ("final_norm", "cost", "u_max"):
        values = np.array([r[key] for r in rows])
        assert summary["percentiles"][key]["p50"] == np.percentile(values, 50)
        assert summary["percentiles"][key]["p95"] == np.percentile(values, 95)
        assert summary["percentiles"][key]["max"] == values.max()
    # the rows are the one-case runs of the drawn inputs
    from sim.engine.run import run_scenario
    from config.scenario import load_scenario
    from sim.engine.summary import summarize

    r = rows[2]
    direct = summarize(run_scenario(load_scenario("benchmark2d", json.loads(r["overrides"])),
                                    _gains(spec), design=False))
    assert direct["cost"] == r["cost"] and direct["final_state_norm"] == r["final_norm"]


def _gains(spec):
    import tempfile
    from pathlib import Path

    from sim.studies.campaign import nominal_table

    path = Path(tempfile.mkdtemp()) / "g.npz"
    path.write_bytes(nominal_table(spec))
    return path


def test_the_batched_path_gives_the_sequential_rows():
    spec = _spec(samples=10)
    sequential = run_campaign(spec)
    batched = run_campaign(spec, batch=4)                   # chunks 4, 4, 2
    assert [r["case"] for r in batched] == list(range(10))
    for a, b in zip(sequential, batched):
        assert a["x0[0]"] == b["x0[0]"] and a["accepted"] == b["accepted"]
        for key in ("cost", "final_norm", "u_max"):
            assert b[key] == pytest.approx(a[key], rel=1e-12, abs=1e-15), key


def test_the_batched_path_refuses_what_it_cannot_run(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)                 # the campaigns' default folders: runs/…
    for scenario, extra in (("rlv", []), ("benchmark2d", ["--controller", "fsdre"]),
                            ("benchmark2d", ["--set", "sensor={noise_std=0.01}"]),
                            ("benchmark2d", ["--set", "discrete=true"])):
        assert main(["campaign", scenario, "--samples", "2", "--batch", "2", "--disperse",
                     "x0[0]=uniform(0.9,1.1)", *extra]) == EXIT_BAD_INPUT
        assert "the batched path does not take" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()     # refused before anything was written


@pytest.mark.parametrize("bad", [["--batch", "2", "--controller", "fsdre"],
                                 ["--disperse", "x0[0]=uniform(1.1,0.9)"],
                                 ["--samples", "0"]])
def test_a_refused_campaign_leaves_an_earlier_one_in_its_folder_as_it_was(tmp_path, capsys,
                                                                          bad):
    """The same folder (--out): the earlier campaign's spec and finished rows stay, so it can
    still be resumed."""
    out = tmp_path / "c"
    out.mkdir()
    spec, rows = out / "campaign.json", out / "rows.jsonl"
    spec.write_text('{"earlier": true}')
    rows.write_text('{"case": 0, "cost": 1.5}\n')
    args = ["campaign", "benchmark2d", "--samples", "2", "--disperse", "x0[0]=uniform(0.9,1.1)"]
    assert main([*args, *bad, "--out", str(out)]) == EXIT_BAD_INPUT
    assert capsys.readouterr().err
    assert spec.read_text() == '{"earlier": true}'
    assert rows.read_text() == '{"case": 0, "cost": 1.5}\n'


@pytest.mark.slow
def test_results_do_not_depend_on_the_number_of_workers():
    spec = _spec(samples=6)
    one = run_campaign(spec)
    two = run_campaign(spec, workers=2)
    assert one == two                                        # every row, bit for bit
    assert run_campaign(spec, workers=2, batch=3) == run_campaign(spec, batch=3)


@pytest.mark.slow
def test_a_small_campaign_end_to_end_and_one_case_re_run_with_its_log(capsys, tmp_path):
    out = tmp_path / "mc"
    argv = ["campaign", "benchmark2d", "--samples", "5", "--seed", "9", "--out", str(out),
            "--json", "--set", "tf=0.3"]
    for d in DISPERSE:
        argv += ["--disperse", d]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["samples"] == 5
    table = pq.read_table(out / "cases.parquet").to_pylist()
    assert [r["case"] for r in table] == list(range(5))
    assert all((out / f).stat().st_size > 5_000 for f in ("histograms.png", "scatter.png"))
    assert json.loads((out / "summary.json").read_text())["accepted"] == summary["accepted"]
    assert main(["campaign-case", str(out), "3", "--json"]) == 0
    rerun = json.loads(capsys.readouterr().out)
    assert rerun["cost"] == table[3]["cost"] and rerun["x0[0]"] == table[3]["x0[0]"]
    assert main(["inspect", rerun["log"]]) == 0                # the case's full MCAP log


@pytest.mark.parametrize("dispersion, words", [
    ("x0[7]=uniform(0,1)", "index 7 outside 'x0'"),
    ("h00=normal(10000,300)", "unknown scenario key 'h00'"),        # a mistyped alias
    ("tf=uniform(-2,-1)", "key 'tf': expected a positive number"),
])
def test_a_dispersion_that_cannot_be_built_is_refused_before_any_case(dispersion, words):
    spec = CampaignSpec("benchmark2d", 2, 1, [dispersion], dict(SHORT))
    with pytest.raises(ConfigError, match="before any case|at their centres") as err:
        run_campaign(spec)
    assert words in str(err.value)


def test_a_case_whose_draw_cannot_run_is_a_row_with_its_error():
    """A draw the scenario refuses for some cases only (a dropout probability of 1 or more):
    those cases are rows with their errors, the others run."""
    spec = CampaignSpec("benchmark2d", 8, 1, ["sensor.dropout=uniform(0.0,3.0)"], dict(SHORT))
    rows = run_campaign(spec)
    failed = [r for r in rows if r["error"]]
    assert failed and len(failed) < len(rows)
    assert all("sensor.dropout" in r["error"] for r in failed)


@pytest.mark.slow
def test_a_lost_cluster_keeps_the_finished_rows_and_resume_finishes_them(tmp_path, capsys):
    """The only worker's cluster goes away mid-run: the finished rows are on disk, the error is
    one line with exit 3, and --resume completes the campaign with the rows of a run that was
    never interrupted."""
    from dask.distributed import LocalCluster

    from sim.studies.campaign import CampaignInterrupted, save_spec

    spec = _spec(samples=8)
    clean = run_campaign(spec)
    cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                           dashboard_address=":0", silence_logs=40)

    def lose_the_cluster(done, total):
        if done == 3:
            cluster.close()

    out = tmp_path / "mc"
    save_spec(out, spec)
    with pytest.raises(CampaignInterrupted, match="cluster was lost after 3 of 8 cases"):
        run_campaign(spec, scheduler=cluster.scheduler_address, progress=lose_the_cluster,
                     out_dir=out)
    journal = [json.loads(line) for line in (out / "rows.jsonl").read_text().splitlines()]
    assert "journal" in journal[0] and len(journal[1:]) == 3      # the header, three rows
    assert main(["campaign", "--resume", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["samples"] == 8
    resumed = pq.read_table(out / "cases.parquet").to_pylist()
    assert resumed == clean                                   # every row, bit for bit


def test_an_unreachable_scheduler_is_one_line_and_exit_3(tmp_path, capsys):
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    argv = ["campaign", "benchmark2d", "--samples", "2", "--set", "tf=0.3", "--out",
            str(tmp_path / "mc"), "--scheduler", f"tcp://127.0.0.1:{port}"]
    assert main(argv) == 3
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "cannot reach the Dask scheduler" in err
    assert (tmp_path / "mc" / "campaign.json").exists()       # resumable


@pytest.mark.slow
def _held_results(cluster) -> int:
    """How many of the campaign's chunks the scheduler holds finished (in a worker's memory)."""
    return sum(1 for key, task in list(cluster.scheduler.tasks.items())
               if "_run_chunk" in str(key) and task.state == "memory")


@pytest.mark.parametrize("hold_an_unfetched_result", [False, True])
def test_a_killed_worker_costs_no_rows(tmp_path, hold_an_unfetched_result):
    """The only worker is SIGKILLed mid-run: its nanny restarts it, the lost chunk is re-run
    (Dask retries), and every row is the uninterrupted run's.

    The campaign runs inside the caller's own ``with Client(...)`` (so that client is Dask's
    current one). With ``hold_an_unfetched_result`` the kill waits until the worker holds a
    finished chunk the campaign has not fetched yet: the kill loses that result, and fetching
    it again waits on it from the campaign client's loop. Tracking the futures on the caller's
    loop instead (``as_completed`` without ``loop``) then fails every time with "Event ... is
    bound to a different event loop", the cold-suite failure this test once showed at random.
    """
    import os
    import signal
    import time

    from dask.distributed import Client, LocalCluster

    spec = _spec(samples=6)
    clean = run_campaign(spec)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      dashboard_address=":0", silence_logs=40) as cluster, \
            Client(cluster) as client:
        pids = list(client.run(os.getpid).values())

        def kill_once(done, total, killed=[]):
            if done == 2 and not killed:
                killed.append(True)
                deadline = time.monotonic() + 60.0
                while (hold_an_unfetched_result and _held_results(cluster) <= done
                       and time.monotonic() < deadline):
                    time.sleep(0.01)
                assert not hold_an_unfetched_result or _held_results(cluster) > done
                os.kill(pids[0], signal.SIGKILL)

        rows = run_campaign(spec, scheduler=cluster.scheduler_address, progress=kill_once,
                            out_dir=tmp_path)
    assert rows == clean


def test_a_journal_line_cut_by_a_crash_does_not_swallow_the_next_row(tmp_path):
    from sim.studies.campaign import RowJournal

    journal = tmp_path / "rows.jsonl"
    journal.write_text('{"case": 0, "cost": 1.5}\n{"case": 1, "co')   # killed mid-line
    rows = RowJournal(tmp_path)
    assert list(rows.rows) == [0]                                   # case 1 will run again
    rows.add({"case": 1, "cost": 2.5})
    rows.close()
    assert sorted(RowJournal(tmp_path).rows) == [0, 1]


def _started_campaign(tmp_path, samples=3):
    out = tmp_path / "mc"
    argv = ["campaign", "benchmark2d", "--samples", str(samples), "--seed", "7",
            "--set", "tf=0.3", "--out", str(out), "--json"]
    for d in DISPERSE:
        argv += ["--disperse", d]
    assert main(argv) == 0
    return out


@pytest.mark.parametrize("edit, words", [
    ({"seed": 8}, "seed 8, but its rows were run with 7"),
    ({"scenario": "rlv"}, "scenario 'rlv', but its rows were run with 'benchmark2d'"),
    ({"dispersions": ["x0[0]=uniform(0.5,1.0)"]}, "dispersions"),
])
def test_resume_refuses_a_campaign_json_edited_after_the_rows_were_run(tmp_path, capsys, edit,
                                                                        words):
    out = _started_campaign(tmp_path)
    spec_file = out / "campaign.json"
    spec = json.loads(spec_file.read_text())
    spec_file.write_text(json.dumps({**spec, **edit, "samples": 5}))
    rows_before = (out / "rows.jsonl").read_text()
    capsys.readouterr()
    assert main(["campaign", "--resume", str(out)]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "edited after the campaign began" in err and words in err and "Traceback" not in err
    assert (out / "rows.jsonl").read_text() == rows_before       # nothing run, nothing added


def test_resume_may_add_samples_to_the_same_spec(tmp_path, capsys):
    out = _started_campaign(tmp_path, samples=2)
    spec_file = out / "campaign.json"
    spec_file.write_text(json.dumps({**json.loads(spec_file.read_text()), "samples": 3}))
    capsys.readouterr()
    assert main(["campaign", "--resume", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["samples"] == 3
    rows = [json.loads(x) for x in (out / "rows.jsonl").read_text().splitlines()]
    assert [r["case"] for r in rows if "case" in r] == [0, 1, 2]     # the first two not re-run


def test_a_second_process_cannot_run_a_campaign_directory_being_run(tmp_path, capsys):
    """The lock a running campaign holds (an flock another open file description cannot take:
    what a second ``--resume`` in another process meets)."""
    import fcntl

    from sim.studies.campaign import LOCK

    out = _started_campaign(tmp_path, samples=2)
    with open(out / LOCK, "a+") as other:
        fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
        other.truncate(0)
        other.write("4242\n")
        other.flush()
        capsys.readouterr()
        assert main(["campaign", "--resume", str(out)]) == EXIT_BAD_INPUT
        err = capsys.readouterr().err
    assert "another process (pid 4242) is running it" in err
    assert main(["campaign", "--resume", str(out), "--json"]) == 0      # released: it runs


@pytest.mark.parametrize("text", ["not json", "[1, 2]", '{"scenario": "benchmark2d"}',
                                  '{"scenario": 3, "samples": 2, "seed": 1, "dispersions": [], '
                                  '"overrides": {}}'])
def test_a_bad_campaign_json_is_one_line(tmp_path, capsys, text):
    out = tmp_path / "mc"
    out.mkdir()
    (out / "campaign.json").write_text(text)
    assert main(["campaign", "--resume", str(out)]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "campaign.json" in err and "Traceback" not in err


def _campaign_argv(out, *extra, disperse=DISPERSE):
    argv = ["campaign", "benchmark2d", "--samples", "3", "--seed", "2", "--set", "tf=0.3",
            "--out", str(out), "--json", *extra]
    for d in disperse:
        argv += ["--disperse", d]
    return argv


def _snapshot(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def test_a_mistyped_dispersion_is_one_line_and_leaves_the_earlier_campaign(tmp_path, capsys):
    out = tmp_path / "mc"
    assert main(_campaign_argv(out)) == 0
    before = _snapshot(out)
    capsys.readouterr()
    code = main(_campaign_argv(out, "--force", disperse=["h00=normal(10000,300)"]))
    err = capsys.readouterr().err
    assert code == EXIT_BAD_INPUT and err.count("\n") == 1
    assert "unknown scenario key 'h00'" in err and "before any case" in err
    assert _snapshot(out) == before                         # untouched, byte for byte


def test_a_campaign_into_an_earlier_ones_folder_needs_force_and_then_replaces_it_whole(
        tmp_path, capsys):
    out = tmp_path / "mc"
    assert main(_campaign_argv(out)) == 0
    before = _snapshot(out)
    capsys.readouterr()
    assert main(_campaign_argv(out, "--seed", "9")) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "holds an earlier campaign" in err and "--force" in err
    assert _snapshot(out) == before
    assert main(_campaign_argv(out, "--seed", "9", "--force")) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["seed"] == 9 and "cases.parquet" in summary["replaced"]
    journal = [json.loads(x) for x in (out / "rows.jsonl").read_text().splitlines()]
    assert journal[0]["spec"]["seed"] == 9 and len(journal) == 4


def test_products_that_fail_to_be_written_leave_no_mix(tmp_path, capsys, monkeypatch):
    """A figure that fails mid-way: none of the new products land (the rows are kept, so the
    campaign can be resumed), and none of the earlier campaign's products remain beside them."""
    import sim.studies.campaign as campaign

    out = tmp_path / "mc"
    assert main(_campaign_argv(out)) == 0
    capsys.readouterr()

    def broken_plot(*args, **kwargs):
        raise RuntimeError("the figure failed")
    monkeypatch.setattr(campaign, "plot_campaign", broken_plot)
    with pytest.raises(RuntimeError, match="the figure failed"):
        main(_campaign_argv(out, "--seed", "9", "--force"))
    names = {p.name for p in out.iterdir()}
    assert {"rows.jsonl", "campaign.json"} <= names
    assert not names & {"cases.parquet", "summary.json", "histograms.png", "scatter.png"}
    assert not any(n.startswith(".products") for n in names)


def test_a_sweep_into_an_earlier_ones_folder_needs_force(tmp_path, capsys):
    argv = ["sweep", "benchmark2d", "--set", "tf=0.2", "--vary", "x0[0]=0.5:1.5:2",
            "--out", str(tmp_path / "sw"), "--json"]
    assert main(argv) == 0
    capsys.readouterr()
    assert main(argv) == EXIT_BAD_INPUT
    assert "holds an earlier sweep" in capsys.readouterr().err
    assert main(argv + ["--force"]) == 0
    assert "sweep.json" in json.loads(capsys.readouterr().out)["replaced"]


def test_a_run_says_which_earlier_products_it_replaced(tmp_path, capsys):
    argv = ["run", "benchmark2d", "--set", "tf=0.2", "--out-dir", str(tmp_path / "r"), "--json"]
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out)["replaced"] == []
    assert main(argv) == 0
    replaced = json.loads(capsys.readouterr().out)["replaced"]
    assert sorted(Path(p).name for p in replaced) == ["gains.npz", "run.mcap"]

"""Interrupted runs, sweeps, campaigns and HIL pairs end with one line, exit 130 (SIGINT) or
143 (SIGTERM), no traceback, and logs closed whole and marked interrupted (docs/cli.md)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from replay.log_reader import read_log
from sim.app import interrupt
from sim.app.main import main


@pytest.fixture(autouse=True)
def interruptible():
    """SIGINT as an interactive shell leaves it (a background or nohup start ignores it, and
    an ignored SIGINT stays ignored, by design), put back after the test."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, before)


def _interrupt_at(monkeypatch, cls, at, signum=signal.SIGINT):
    """``cls.__call__`` (a progress callback) sends ``signum`` to this process once ``done``
    reaches ``at``: the signal arrives as it would from a terminal or a ``kill``."""
    original = cls.__call__

    def call(self, done, total):
        original(self, done, total)
        if done >= at:
            os.kill(os.getpid(), signum)
    monkeypatch.setattr(cls, "__call__", call)


@pytest.mark.parametrize("signum, code, name", [(signal.SIGINT, 130, "SIGINT"),
                                                (signal.SIGTERM, 143, "SIGTERM")])
def test_a_run_interrupted_in_its_loop(monkeypatch, capsys, tmp_path, signum, code, name):
    _interrupt_at(monkeypatch, interrupt.LoopProgress, 1000, signum)
    out = tmp_path / "run"
    assert main(["run", "benchmark2d", "--out-dir", str(out), "--log-writer", "inline"]) == code
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0]
    assert err[0].startswith(f"thetad: interrupted ({name}) during the loop at cycle ")
    assert f"closed: {out / 'run.mcap'} (marked interrupted)" in err[0]
    log = read_log(out / "run.mcap")
    cycle = int(err[0].split("at cycle ")[1].split(";")[0])
    assert log.ending == {"status": "interrupted", "reason": name, "cycles": str(cycle)}
    assert not log.complete and main(["inspect", str(out / "run.mcap")]) == 5


def test_a_run_interrupted_in_its_design_writes_nothing(monkeypatch, capsys, tmp_path):
    import sim.engine.boot as boot

    def design_interrupted(plan, x0, inputs=None):
        raise KeyboardInterrupt
    monkeypatch.setattr(boot, "design_table", design_interrupted)
    out = tmp_path / "run"
    assert main(["run", "benchmark2d", "--out-dir", str(out)]) == 130
    err = capsys.readouterr().err
    assert err == ("thetad: interrupted (SIGINT) during the gain-table design and boot; nothing "
                   "was written\n")
    assert not any(out.iterdir())


def test_a_campaign_interrupted_then_resumed_has_every_row_of_an_uninterrupted_one(
        monkeypatch, capsys, tmp_path):
    argv = ["campaign", "benchmark2d", "--samples", "6", "--seed", "3", "--set", "tf=0.3",
            "--disperse", "x0[0]=uniform(0.5,1.5)", "--json"]
    assert main(argv + ["--out", str(tmp_path / "clean")]) == 0
    capsys.readouterr()
    with monkeypatch.context() as m:
        _interrupt_at(m, interrupt.StudyProgress, 2)
        assert main(argv + ["--out", str(tmp_path / "cut")]) == 130
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "during case 3 of 6" in err
    assert f"finish it with 'thetad campaign --resume {tmp_path / 'cut'}'" in err
    assert main(["campaign", "--resume", str(tmp_path / "cut"), "--json"]) == 0
    import pyarrow.parquet as pq
    assert (pq.read_table(tmp_path / "cut" / "cases.parquet").to_pylist()
            == pq.read_table(tmp_path / "clean" / "cases.parquet").to_pylist())


def test_a_sweep_interrupted_names_its_case(monkeypatch, capsys, tmp_path):
    _interrupt_at(monkeypatch, interrupt.StudyProgress, 1)
    code = main(["sweep", "benchmark2d", "--set", "tf=0.2", "--vary", "x0[0]=0.5:1.5:3",
                 "--out", str(tmp_path / "sw")])
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert code == 130 and len(lines) == 1 and "during case 2 of 3" in lines[0]


@pytest.mark.slow
def test_ctrl_c_to_a_real_run_process(tmp_path):
    """SIGINT to a thetad process in its loop (the log is growing): one line, exit 130, the
    log whole and interrupted."""
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "sim.app.main", "run", "benchmark2d", "--set",
                             "tf=400", "--out-dir", str(out)], stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path, env={**os.environ, "PYTHONPATH": os.getcwd()},
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        log = out / "run.mcap"
        if log.exists() and log.stat().st_size > 200_000:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert "Traceback" not in err and lines[-1].startswith("thetad: interrupted (SIGINT)")
    log = read_log(out / "run.mcap")
    assert log.ending is not None, (lines, log.error)
    assert log.ending["status"] == "interrupted" and not log.complete


def test_a_closed_pipe_ends_quietly(tmp_path):
    """`thetad run … --json | true`: the reader is gone before the summary is written; the
    command ends with the shell's SIGPIPE code and no traceback."""
    cmd = (f"{sys.executable} -m sim.app.main run benchmark2d --set tf=0.1 --json "
           f"--out-dir {tmp_path / 'r'} | true; echo ${{PIPESTATUS[0]}}")
    done = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "PYTHONPATH": os.getcwd()})
    assert done.stdout.strip() == "141" and "Traceback" not in done.stderr, done.stderr


def test_deferred_blocks_nest_and_a_second_ctrl_c_escapes():
    """Nested blocks (a close inside a close) raise once, when the outermost ends; a second
    SIGINT while one is held raises at once."""
    from telemetry.signals import deferred

    done = []
    with pytest.raises(KeyboardInterrupt):
        with deferred():
            with deferred():
                os.kill(os.getpid(), signal.SIGINT)
                done.append("inner")
            done.append("outer")                   # the inner block did not raise
    assert done == ["inner", "outer"]
    with pytest.raises(KeyboardInterrupt):
        with deferred():
            os.kill(os.getpid(), signal.SIGINT)
            os.kill(os.getpid(), signal.SIGINT)    # raises here
            done.append("never")
    assert "never" not in done
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler     # put back


def test_an_ignored_sigint_stays_ignored():
    """A command started with SIGINT ignored (``nohup``, a background job) does not take it
    over: the shell's choice holds."""
    from telemetry import signals

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    previous = signals.install()
    try:
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        assert signal.getsignal(signal.SIGTERM) is signals._handler
    finally:
        signals.restore(previous)

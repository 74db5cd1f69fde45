"""A run killed hard (SIGKILL) leaves an MCAP whose complete part reads back."""

import json
import signal
import struct
import subprocess
import sys

import pytest

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader


def _recover(path):
    """Every complete message of a possibly truncated MCAP file."""
    out = []
    with open(path, "rb") as fh:
        try:
            for _schema, channel, message in NonSeekingReader(fh).iter_messages(log_time_order=False):
                out.append((channel.topic, json.loads(message.data)))
        except (McapError, struct.error):     # the reader stops at the torn record
            pass
    return out


def test_sigkill_mid_run_loses_at_most_one_flush_window(tmp_path):
    kill_at, flush = 1234, 100
    log = tmp_path / "run.mcap"
    proc = subprocess.run(
        [sys.executable, "-m", "sim.app.main", "run", "benchmark2d", "--json", "--out", str(log),
         "--out-dir", str(tmp_path), "--flush-every", str(flush),
         "--set", f'faults=[{{kind="kill", at_cycle={kill_at}}}]'],
        capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    messages = _recover(log)
    cycles = sorted({body["cycle"] for topic, body in messages if topic == "/fsw/command"})
    assert cycles == list(range(len(cycles)))              # contiguous from cycle 0
    assert len(cycles) >= kill_at + 1 - flush               # at most one flush window lost
    assert len(cycles) <= kill_at + 1
    assert all(body["u"]["u1"] is not None for topic, body in messages if topic == "/fsw/command")


#: the killed runs fly 16 s (16,000 cycles, ~1 s of loop): long enough that a kill at a random
#: wall-clock moment lands mid-run, not after a run that finished first
KILLED_TF = "tf=16.0"


def _run_killed(tmp_path, name, kill_at=None, flush=50):
    log = tmp_path / f"{name}.mcap"
    faults = [] if kill_at is None else ["--set", f'faults=[{{kind="kill", at_cycle={kill_at}}}]']
    cmd = [sys.executable, "-m", "sim.app.main", "run", "benchmark2d", "--json", "--out", str(log),
           "--out-dir", str(tmp_path), "--flush-every", str(flush), "--gains",
           str(tmp_path / "g.npz"), "--set", KILLED_TF, *faults]
    return log, cmd


@pytest.fixture
def gains(tmp_path):
    from sim.app.main import main

    assert main(["design", "benchmark2d", "--out", str(tmp_path / "g.npz"),
                 "--set", KILLED_TF]) == 0


def _check_prefix(log, flush, kill_at=None):
    messages = _recover(log)
    cycles = sorted({body["cycle"] for topic, body in messages if topic == "/fsw/command"})
    assert cycles == list(range(len(cycles)))              # contiguous from cycle 0
    if kill_at is not None:
        assert kill_at + 1 - flush <= len(cycles) <= kill_at + 1
    for topic in ("/truth/state", "/fsw/sensor", "/fsw/terms", "/fsw/timing", "/sim/cost"):
        seqs = sorted(body["cycle"] for t, body in messages if t == topic)
        assert seqs == list(range(len(seqs))), topic      # every channel is a clean prefix too
    return len(cycles)


@pytest.mark.slow
@pytest.mark.parametrize("trial", range(6))
def test_sigkill_at_random_cycles_always_reads_back_to_the_last_flush(tmp_path, gains, trial):
    import random

    rng = random.Random(20261214 + trial)
    kill_at, flush = rng.randrange(0, 3999), rng.choice([1, 10, 50, 100, 250])
    log, cmd = _run_killed(tmp_path, f"k{trial}", kill_at, flush)
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    _check_prefix(log, flush, kill_at)


@pytest.mark.slow
@pytest.mark.parametrize("trial", range(4))
def test_sigkill_from_outside_at_random_times_leaves_a_clean_prefix(tmp_path, gains, trial):
    """Killed at a random wall-clock moment: possibly mid-write of a chunk."""
    import random
    import time

    rng = random.Random(7 + trial)
    log, cmd = _run_killed(tmp_path, f"o{trial}", flush=rng.choice([10, 100]))
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    under_way = (tmp_path / "g.npz").stat().st_size + 200_000      # past the attached table
    while (not log.exists() or log.stat().st_size < under_way) and proc.poll() is None:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    time.sleep(rng.uniform(0.0, 0.3))
    proc.kill()
    proc.wait(timeout=30)
    if proc.returncode == 0:           # finished before the kill: then the file is complete
        return
    assert _check_prefix(log, flush=0) > 0

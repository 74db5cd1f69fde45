"""The log's writer failing mid-run (the file may not grow: a full disk, a file-size limit)."""

import json
import resource
import signal
import subprocess
import sys

import pytest

from sim.app.main import EXIT_LOG_DAMAGED, EXIT_RUN_ABORTED, main


def _limit_file_size(limit):
    def apply():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)      # writes fail with EFBIG instead
    return apply


@pytest.mark.slow
def test_a_log_that_cannot_grow_stops_the_run_cleanly_and_stays_readable(tmp_path, capsys):
    gains, log = tmp_path / "g.npz", tmp_path / "run.mcap"
    assert main(["design", "benchmark2d", "--out", str(gains)]) == 0
    capsys.readouterr()
    proc = subprocess.run(
        [sys.executable, "-m", "sim.app.main", "run", "benchmark2d", "--gains", str(gains), "--out",
         str(log), "--json", "--flush-every", "50"],
        preexec_fn=_limit_file_size(1_600_000), capture_output=True, text=True, timeout=120)
    assert proc.returncode == EXIT_RUN_ABORTED, proc.stderr
    assert "writing failed at cycle" in proc.stderr and "File too large" in proc.stderr
    assert "Traceback" not in proc.stderr and proc.stdout == ""
    assert main(["inspect", str(log), "--json"]) == EXIT_LOG_DAMAGED
    info = json.loads(capsys.readouterr().out)
    stopped = int(proc.stderr.split("reads back up to cycle ")[1].split()[0])
    assert 0 < info["cycles"] and info["cycles"] >= stopped - 50    # ≤ one flush window lost
    assert info["log"]["complete"] is False

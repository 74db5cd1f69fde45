"""A run killed hard (SIGKILL) leaves an MCAP whose complete part reads back."""

import json
import signal
import struct
import subprocess
import sys

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader


def _recover(path):
    """Every complete message of a possibly truncated MCAP file."""
    out = []
    with open(path, "rb") as fh:
        try:
            for _schema, channel, message in NonSeekingReader(fh).iter_messages(log_time_order=False):
                out.append((channel.topic, message.sequence, json.loads(message.data)))
        except (McapError, struct.error):     # the reader stops at the torn record
            pass
    return out


def test_sigkill_mid_run_loses_at_most_one_flush_window(tmp_path):
    kill_at, flush = 1234, 100
    log = tmp_path / "run.mcap"
    proc = subprocess.run(
        [sys.executable, "-m", "sim.cli", "run", "benchmark2d", "--json", "--out", str(log),
         "--out-dir", str(tmp_path), "--flush-every", str(flush),
         "--set", f'faults=[{{kind="kill", at_cycle={kill_at}}}]'],
        capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    messages = _recover(log)
    cycles = sorted({seq for topic, seq, _ in messages if topic == "/fsw/command"})
    assert cycles == list(range(len(cycles)))              # contiguous from cycle 0
    assert len(cycles) >= kill_at + 1 - flush               # at most one flush window lost
    assert len(cycles) <= kill_at + 1
    assert all(body["u"]["u1"] is not None for topic, _, body in messages if topic == "/fsw/command")

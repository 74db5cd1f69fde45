"""The log-writer process writes the same bytes as the in-process log, and a writer that dies or
fails stops the run with its reason, never silently."""

from __future__ import annotations

import os

import pytest

from config.scenario import load_scenario
from fsw.errors import ConfigError
from sim.engine.formation_run import run_consensus
from sim.engine.run import outputs_of, run_scenario
from telemetry import log_writer
from telemetry.cycle_rows import FRAME_SCHEDULED, CycleRow, VehicleNames
from telemetry.log_writer import LogSpec, ProcessLog
from telemetry.mcap_sink import LogWriteError


def _messages(path):
    """Every message of a log in file order: (topic, log time, body), the measured (wall-clock)
    fields and events left out of thetad's JSON, the Foxglove protobuf messages as their bytes."""
    import json

    from mcap.reader import make_reader

    out = []
    with open(path, "rb") as fh:
        for _schema, channel, message in make_reader(fh).iter_messages(log_time_order=False):
            if channel.message_encoding != "json":
                out.append((channel.topic, message.log_time, message.data))
                continue
            body = json.loads(message.data)
            if channel.topic == "/fsw/events" and body["kind"] in ("slip", "degraded"):
                continue                          # wall-clock events: a slow step on a busy machine
            if channel.topic == "/fsw/timing":
                body.pop("step_ns")
            if channel.topic == "/sim/outcome":
                body["summary"] = {k: v for k, v in body["summary"].items() if k != "timing"}
            out.append((channel.topic, message.log_time, body))
    return out


@pytest.mark.parametrize("name, sets", [
    ("benchmark2d", {"tf": 0.3, "faults": [{"kind": "sensor_dropout", "start_s": 0.1,
                                             "end_s": 0.12}]}),
    ("consensus", {"tf": 0.3}),                                  # three vehicles and a leader
    ("j2formation", {"horizon": "", "tf": 400.0}),               # /tf and /poses
])
def test_the_writer_process_and_the_inline_log_write_the_same_messages(tmp_path, name, sets):
    """``overrun = "none"``: a slow step on a busy machine only counts a slip (left out of the
    comparison), it does not change the commands as the anytime plan would."""
    sets = {**sets, "overrun": "none"}
    logs = {}
    for writer in ("inline", "process"):
        path = tmp_path / f"{writer}.mcap"
        outputs = outputs_of(path, flush_every=25, log_writer=writer)
        (run_consensus if name == "consensus" else run_scenario)(
            load_scenario(name, sets), tmp_path / "g.npz", design=writer == "inline",
            outputs=outputs)
        logs[writer] = _messages(path)
    assert len(logs["process"]) > 200
    assert logs["process"] == logs["inline"]


def test_the_same_rows_make_the_same_bytes_either_way(tmp_path):
    """Rows, events and outcomes of two vehicles, one with orbit bodies (/tf, /poses)."""
    from telemetry.log_writer import InlineLog

    files = {}
    for writer in ("inline", "process"):
        spec = _spec(tmp_path, 7)._replace(path=str(tmp_path / f"{writer}.mcap"), vehicles=(
            VehicleNames("sat1", ("chief_rx", "chief_ry", "chief_rz"), ("a", "b"), ("u",), "eci", 0),
            VehicleNames("sat2", ("a", "b"), ("a", "b"), ("u",), "plant", 1000)))
        log = (InlineLog if writer == "inline" else ProcessLog)(spec)
        for row in _rows(0, 60):
            log.row(row._replace(vehicle="sat1", truth=[7000.0, 1.0, float(row.k)]))
            if row.k % 13 == 0:
                log.event("sat2", row.k, row.t_ns, "mode", f"changed at {row.k}")
                log.event(None, row.k, row.t_ns, "fault", "window opens")
            log.row(row._replace(vehicle="sat2", state_cost=float("nan")))
        log.settle()
        log.outcome("sat1", 60, 60_000, {"cost": 1.5})
        log.outcome("sat2", 60, 60_000, {"cost": None})
        info = log.close()
        assert info["messages"] > 700
        files[writer] = (tmp_path / f"{writer}.mcap").read_bytes()
    assert files["process"] == files["inline"]


def test_an_unknown_writer_is_refused_before_the_run(tmp_path):
    with pytest.raises(ConfigError, match="--log-writer 'thread'"):
        run_scenario(load_scenario("benchmark2d", {"tf": 0.1}), tmp_path / "g.npz",
                     log_path=tmp_path / "run.mcap", log_writer="thread")
    assert not (tmp_path / "run.mcap").exists()


def _rows(k0: int, k1: int):
    for k in range(k0, k1):
        yield CycleRow(None, k, k * 1000, [1.0, 2.0], True, [1.0, 2.0], None, [0.5], [0.5], k, 3,
                       3, "none", [[0.1], [0.2], [0.2]], [1.0, 0.5, 0.1], 900, "ok", 0.1, 0.2)


def _spec(tmp_path, flush_every=10):
    gains = tmp_path / "table.bin"
    gains.write_bytes(b"\0" * 64)
    names = VehicleNames(None, ("a", "b"), ("a", "b"), ("u",), "plant", 1000)
    return LogSpec(str(tmp_path / "run.mcap"), {"run": {"scenario": "test"}}, flush_every, 0,
                   (("gains.npz", str(gains)),), (names,))


def test_a_writer_process_that_dies_stops_the_run_with_its_exit_code(tmp_path):
    log = ProcessLog(_spec(tmp_path))
    for row in _rows(0, 15):
        log.row(row)
    log.settle()
    log._proc.kill()
    log._proc.wait()
    with pytest.raises(LogWriteError, match=r"log-writer process ended unexpectedly \(exit code -9\)"):
        for row in _rows(15, 200):
            log.row(row)
    assert log.close() == {}                           # closed already: nothing more to do


def test_a_table_the_writer_cannot_read_is_reported_with_the_writers_words(tmp_path):
    spec = _spec(tmp_path)._replace(attachments=(("gains.npz", str(tmp_path / "missing.npz")),))
    log = ProcessLog(spec)
    with pytest.raises(LogWriteError, match="missing.npz"):
        for row in _rows(0, 50):
            log.row(row)
        log.settle()


def _cut_writes(monkeypatch, fd, writev_share, rest):
    """The work pipe's writes cut short: ``writev`` on ``fd`` writes only ``writev_share`` of
    what it is given, and every ``os.write`` on ``fd`` after it is ``rest(fd, data)``."""
    real_write = os.write
    real_writev = os.writev

    def writev(to, parts):
        if to != fd:
            return real_writev(to, parts)
        data = b"".join(parts)
        return real_write(to, data[:int(len(data) * writev_share)])

    def write(to, data):
        return rest(to, data) if to == fd else real_write(to, data)

    monkeypatch.setattr(log_writer.os, "writev", writev)
    monkeypatch.setattr(log_writer.os, "write", write)


@pytest.mark.parametrize("share", [0.0, 0.5])
def test_a_hand_over_cut_by_ctrl_c_ends_the_log_without_hanging(tmp_path, monkeypatch, share):
    """Ctrl-C before a frame's first byte or after half of it (the rest of the write
    interrupted): no further frame may follow; close() ends the child, which keeps what it
    was handed before (the log reads back as incomplete)."""
    import threading

    from replay.log_reader import read_log

    log = ProcessLog(_spec(tmp_path))
    for row in _rows(0, 35):
        log.row(row)
    log.settle()

    def interrupted(fd, data):
        raise KeyboardInterrupt
    if share == 0.0:
        monkeypatch.setattr(log_writer.os, "writev", lambda fd, parts: interrupted(fd, parts))
    else:
        _cut_writes(monkeypatch, log._work, share, interrupted)
    with pytest.raises(KeyboardInterrupt):
        for row in _rows(35, 60):
            log.row(row)
    monkeypatch.undo()
    done = threading.Thread(target=log.close, daemon=True)
    done.start()
    done.join(20)
    assert not done.is_alive()
    read = read_log(tmp_path / "run.mcap")
    assert not read.complete
    assert sorted({m["cycle"] for m in read.messages["/fsw/command"]}) == list(range(35))


def test_a_frame_the_pipe_takes_in_pieces_arrives_whole(tmp_path, monkeypatch):
    """A write the pipe takes only in part (a signal between): the rest follows, 7 bytes at
    a time here, and the log reads back complete, every cycle in it."""
    import threading

    from replay.log_reader import read_log

    log = ProcessLog(_spec(tmp_path))
    real_write = os.write
    _cut_writes(monkeypatch, log._work, 0.3, lambda fd, data: real_write(fd, bytes(data[:7])))
    for row in _rows(0, 60):
        log.row(row)
    done = threading.Thread(target=log.close, daemon=True)     # a lost byte would hang it
    done.start()
    done.join(20)
    assert not done.is_alive()
    read = read_log(tmp_path / "run.mcap")
    assert read.complete
    assert sorted({m["cycle"] for m in read.messages["/fsw/command"]}) == list(range(60))


def test_the_summary_says_which_writer_wrote_the_log(tmp_path, capsys):
    import json

    from sim.app.main import main

    args = ["run", "benchmark2d", "--set", "tf=0.05", "--out-dir", str(tmp_path)]
    assert main([*args, "--log-writer", "process", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["log"]["writer"] == "process"
    assert main([*args, "--log-writer", "inline"]) == 0
    assert "written inline" in capsys.readouterr().out


def test_a_writer_serves_the_next_log_after_a_clean_close_and_not_after_a_failure(tmp_path):
    """A closed log's child becomes the process's spare: the next log is written by it (the
    same bytes as inline); a child that failed is not taken again."""
    import telemetry.log_writer as lw
    from telemetry.log_writer import InlineLog

    lw._spare = None
    pids, files = [], {}
    for name in ("first", "second", "inline"):
        spec = _spec(tmp_path)._replace(path=str(tmp_path / f"{name}.mcap"))
        log = InlineLog(spec) if name == "inline" else ProcessLog(spec)
        if name != "inline":
            pids.append(log._proc.pid)
        for row in _rows(0, 40):
            log.row(row)
        log.settle()
        log.close()
        files[name] = (tmp_path / f"{name}.mcap").read_bytes()
    assert pids[0] == pids[1] and lw._spare is not None and lw._spare.pid == pids[0]
    assert files["first"] == files["second"] == files["inline"]

    bad = _spec(tmp_path)._replace(path=str(tmp_path / "bad.mcap"),
                                   attachments=(("gains.npz", str(tmp_path / "missing.npz")),))
    log = ProcessLog(bad)
    assert log._proc.pid == pids[0]
    with pytest.raises(LogWriteError, match="missing.npz"):
        for row in _rows(0, 50):
            log.row(row)
        log.settle()
    assert log.close() == {}                        # a failed log is not handed back
    assert lw._spare is None or lw._spare.pid != pids[0]
    with pytest.raises(LogWriteError, match="written to after it was closed"):
        log.row(next(_rows(0, 1)))
    again = ProcessLog(_spec(tmp_path)._replace(path=str(tmp_path / "again.mcap")))
    assert again._proc.pid != pids[0]
    for row in _rows(0, 20):
        again.row(row)
    again.close()
    assert (tmp_path / "again.mcap").read_bytes()
    with pytest.raises(LogWriteError, match="written to after it was closed"):
        again.event(None, 21, 21_000, "mode", "late")      # its child serves the next log now


def test_auto_takes_a_waiting_writer_even_for_a_short_run(tmp_path):
    """``auto`` writes a short run inline unless a writer whose start is paid waits (one that
    has said it is ready, or has written a log of this process already): then the process."""
    import time

    import telemetry.log_writer as lw
    from sim.engine.observers.mcap import writer_for

    from config.plan import plan_of

    scenario = load_scenario("benchmark2d", {"tf": 0.1})
    short = plan_of(scenario)
    if lw._spare is not None:
        lw._spare.kill()
        lw._spare.wait()
    lw._spare = None
    assert not lw.writer_waiting() and writer_for({}, short) == "inline"
    lw.prestart_writer()                           # started, still importing: inline
    assert not lw.writer_waiting() and writer_for({}, short) == "inline"
    deadline = time.monotonic() + 30.0
    while not lw.writer_waiting() and time.monotonic() < deadline:
        time.sleep(0.02)
    assert writer_for({}, short) == "process"      # it has said ready: its start is paid
    log = ProcessLog(_spec(tmp_path))
    assert lw._spare is None and not lw.writer_waiting()     # taken
    for row in _rows(0, 20):
        log.row(row)
    log.close()
    assert lw.writer_waiting() and writer_for({}, short) == "process"
    assert writer_for({"writer": "inline"}, short) == "inline"
    summary = run_scenario(scenario, tmp_path / "g.npz", log_path=tmp_path / "short.mcap")
    assert summary.log["writer"] == "process" and summary.log["messages"] > 0


@pytest.mark.parametrize("name, sets", [
    ("benchmark2d", {"tf": 0.2, "faults": [{"kind": "sensor_dropout", "start_s": 0.05,
                                             "end_s": 0.07}]}),
    ("consensus", {"tf": 0.2}),                                  # a leader the log only sees
    ("rlv", {"tf": 1000.0}),                                     # schedule values
    ("rlv", {"tf": 1000.0, "sensor.bias": 0.25}),               # frames remade with a bias
    ("benchmark2d", {"tf": 0.2, "sensor.noise_std": 0.01,        # frames kept a cycle, the
                     "sensor.delay_cycles": 3}),                 # first three invalid
])
def test_the_column_windows_are_the_rows(tmp_path, name, sets, monkeypatch):
    """What the loop hands the writer process (windows of the run's own columns, read back by
    rows_of_columns) is the rows cycle_row makes of the same cycles, to the bit (repr tells
    -0.0 from 0.0)."""
    import sim.engine.observers.mcap as mcap_observer
    import telemetry.log_writer as lw
    from sim.engine.log_rows import cycle_row
    from telemetry import cycle_rows
    from telemetry.cycle_rows import rows_of_columns, window_finite

    made, windows = [], []
    on_cycle = mcap_observer.McapObserver.on_cycle

    def keep(self, k, t_ns, cycle):
        made.extend(cycle_row(k, t_ns, c) for c in cycle)
        assert self._columns is not None and self._columns.ready
        on_cycle(self, k, t_ns, cycle)

    real_columns, real_init, specs = lw.ProcessLog.columns, lw.ProcessLog.__init__, []

    def hand(self, window):
        windows.append(window)
        real_columns(self, window)

    def opened(self, spec):
        specs.append(spec)
        real_init(self, spec)

    monkeypatch.setattr(mcap_observer.McapObserver, "on_cycle", keep)
    monkeypatch.setattr(lw.ProcessLog, "columns", hand)
    monkeypatch.setattr(lw.ProcessLog, "__init__", opened)
    (run_consensus if name == "consensus" else run_scenario)(
        load_scenario(name, sets), tmp_path / "g.npz",
        outputs=outputs_of(tmp_path / "p.mcap", flush_every=10, log_writer="process"))
    assert len(windows) > 2
    read = [r for w in windows for r in rows_of_columns(w)]
    assert len(read) == len(made) > 20
    assert repr(read) == repr(made)
    # a window is finite (its rows skip their own check) only when every number of it is:
    # one NaN or infinity in any of its columns, and the window is not
    assert all(window_finite(w) for w in windows)
    poisoned_windows = list(_with_one_non_finite_number(windows[1]))
    assert len(poisoned_windows) >= 6
    numbers = (3, 5, 6, 7, 8, 13, 14, 17, 18)         # a row's fields that hold its numbers
    for poisoned in poisoned_windows:
        assert not window_finite(poisoned)
        assert not all(cycle_rows._all_finite(*(r[i] for i in numbers))
                       for r in rows_of_columns(poisoned))
    # and the writer flags it: each poisoned window written as the log-writer process writes
    # one has exactly one message that names its non-finite value
    for i, poisoned in enumerate(poisoned_windows):
        path = tmp_path / f"poisoned{i}.mcap"
        log = lw.InlineLog(specs[0]._replace(path=str(path), attachments=()))
        log.columns(poisoned)
        log.close()
        flagged = [body for _, _, body in _messages(path)
                   if isinstance(body, dict) and "_nonfinite" in body]
        assert len(flagged) == 1, (i, flagged)


def _with_one_non_finite_number(window):
    """Copies of a column window, each with one NaN or infinity in one of its columns."""
    import copy
    import struct

    bad = struct.pack("<d", float("nan"))
    for v_index, v in enumerate(window["vehicles"]):
        places = [("truth",), ("x",)]
        if v["kinds"][-1] & FRAME_SCHEDULED:   # the last frame has a schedule value to break
            places.append(("schedule",))
        if "flight" in v:
            places += [("flight", "floats"), ("flight", "u_applied"), ("flight", "costs")]
        for place in places:
            out = copy.deepcopy(window)
            holder = out["vehicles"][v_index]
            for key in place[:-1]:
                holder = holder[key]
            value = holder[place[-1]]
            if isinstance(value, tuple):                                     # (bytes, width)
                holder[place[-1]] = (bad + value[0][8:], value[1])
            else:
                holder[place[-1]] = value[:-8] + bad
            yield out
            if place == ("flight", "costs"):        # the last cycle's state cost, too
                out = copy.deepcopy(window)
                flight = out["vehicles"][v_index]["flight"]
                flight["costs"] = value[:-16] + bad + value[-8:]
                yield out


def test_a_run_of_known_length_hands_its_last_window_over_in_fifths(tmp_path, monkeypatch):
    """The 2-D benchmark runs all its 200 cycles: windows of 10 (the flush window), the last
    10 cycles in windows of 2, so the writer has 2 cycles left to write when the loop ends."""
    import telemetry.log_writer as lw

    sizes = []
    real_columns = lw.ProcessLog.columns

    def hand(self, window):
        sizes.append((window["k0"], len(window["t_ns"]) // 8))   # int64 bytes
        real_columns(self, window)

    monkeypatch.setattr(lw.ProcessLog, "columns", hand)
    run_scenario(load_scenario("benchmark2d", {"tf": 0.2}), tmp_path / "g.npz",
                 outputs=outputs_of(tmp_path / "p.mcap", flush_every=10, log_writer="process"))
    assert sizes == [(k0, 10) for k0 in range(0, 190, 10)] + [(k0, 2) for k0 in range(190, 200, 2)]


def test_a_run_that_stops_early_logs_the_same_cycles_either_way(tmp_path, monkeypatch):
    """The flight software fails at cycle 60 (flush window 100): the process log still gets
    the cycles its column window held (handed over when the log closes), as the inline log
    has them: 60 cycles each."""
    from fsw.executive.flight_executive import FlightExecutive

    tick = FlightExecutive.tick

    def failing(self, frame, feedback=None):
        if self.scheduler.tick == 60:
            raise RuntimeError("flight software fault")
        return tick(self, frame, feedback)

    monkeypatch.setattr(FlightExecutive, "tick", failing)
    counts = {}
    for writer in ("inline", "process"):
        path = tmp_path / f"{writer}.mcap"
        with pytest.raises(RuntimeError, match="flight software fault"):
            run_scenario(load_scenario("benchmark2d", {"tf": 0.1}), tmp_path / "g.npz",
                         design=writer == "inline",
                         outputs=outputs_of(path, flush_every=100, log_writer=writer))
        counts[writer] = sum(1 for topic, _, _ in _messages(path) if topic == "/fsw/timing")
    assert counts == {"inline": 60, "process": 60}


def test_named_fields_are_dict_zip_of_the_names_and_refuse_a_short_vector():
    from telemetry.cycle_rows import named_fields

    names = ("x1", "x 2", 'a"b', "c'}d", "é")
    values = [1.0, -0.0, float("nan"), 4.5, 1e-300]
    made = named_fields(names)(values)
    assert list(made.items()) == list(dict(zip(names, values)).items())
    assert named_fields(())([]) == {}
    with pytest.raises(IndexError):
        named_fields(names)(values[:-1])

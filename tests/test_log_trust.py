"""Logs that lie about themselves are read as what they are (docs/reliability.md, "Trust"):
every CRC validated, cycles contiguous per channel, unknown compression refused, and an
end-of-run record that says how the run ended; anything short of a completed run is INCOMPLETE
(exit 5) in every reader."""

from __future__ import annotations

import json

import numpy as np
import pytest

from config.scenario import load_scenario
from replay.log_errors import LogError
from replay.log_reader import read_log
from sim.app.main import main
from config.cli import EXIT_LOG_DAMAGED
from sim.engine.run import run_scenario

SHORT = {"tf": 1.0, "dt": 0.001}


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    """A whole log of a completed 2-D run (1000 cycles, flushed every 100: ten chunks)."""
    folder = tmp_path_factory.mktemp("log")
    path = folder / "run.mcap"
    run_scenario(load_scenario("benchmark2d", SHORT), folder / "gains.npz", log_path=path,
                 log_writer="inline")
    return path


def _rewritten(src, out, keep=lambda topic, message: True, metadata=lambda name, rec: rec):
    """``src`` copied record by record into a new, well-formed MCAP (fresh CRCs, summary and
    index) with the messages ``keep`` refuses left out and the metadata records changed by
    ``metadata`` (None: left out): a crafted file, not a damaged one."""
    from mcap.records import Attachment, Channel, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
    from mcap.writer import Writer

    with open(src, "rb") as fh, open(out, "wb") as dst:
        writer = Writer(dst)
        writer.start()
        topics = {}
        for r in StreamReader(fh).records:
            if isinstance(r, Schema):
                writer.register_schema(r.name, r.encoding, r.data)
            elif isinstance(r, Channel):
                topics[r.id] = r.topic
                writer.register_channel(r.topic, r.message_encoding, r.schema_id, r.metadata)
            elif isinstance(r, Message):
                if keep(topics[r.channel_id], json.loads(r.data) if r.data[:1] == b"{" else {}):
                    writer.add_message(r.channel_id, r.log_time, r.data, r.publish_time,
                                       r.sequence)
            elif isinstance(r, Metadata):
                rec = metadata(r.name, dict(r.metadata))
                if rec is not None:
                    writer.add_metadata(r.name, rec)
            elif isinstance(r, Attachment):
                writer.add_attachment(r.create_time, r.log_time, r.name, r.media_type, r.data)
        writer.finish()
    return out


def _inspect_code(path, capsys):
    capsys.readouterr()
    code = main(["inspect", str(path)])
    return code, capsys.readouterr().out


def test_a_completed_run_reads_complete_with_its_end_record(logged):
    log = read_log(logged)
    assert log.complete and log.error == ""
    assert log.ending == {"status": "completed", "reason": "", "cycles": "1000"}


def test_a_faithful_copy_reads_complete(logged, tmp_path):
    """The rewriting itself changes nothing the reader checks (the tests below rely on it)."""
    copy = _rewritten(logged, tmp_path / "copy.mcap")
    assert read_log(copy).complete


def test_every_one_of_twenty_bit_flips_is_found(logged, tmp_path, capsys):
    """Random single-bit flips anywhere (data, chunks, metadata, summary, footer): each one
    reads INCOMPLETE and inspect exits 5; before CRCs were validated, 8 of 20 read complete."""
    data = logged.read_bytes()
    rng = np.random.default_rng(20)
    positions = list(rng.integers(8, len(data) - 8, 16)) + list(
        rng.integers(len(data) - 4000, len(data) - 8, 4))          # four in the summary's end
    for pos in positions:
        flipped = bytearray(data)
        flipped[pos] ^= 1 << int(rng.integers(0, 8))
        path = tmp_path / "flip.mcap"
        path.write_bytes(bytes(flipped))
        try:
            log = read_log(path)
        except LogError:
            continue                                  # nothing readable: also refused
        assert not log.complete, f"a flip at byte {pos} read complete"
        assert _inspect_code(path, capsys)[0] == EXIT_LOG_DAMAGED


def test_cycles_removed_from_a_well_formed_file_are_found(logged, tmp_path, capsys):
    """Cycles 500-599 left out of a file that is otherwise whole (fresh CRCs and summary):
    INCOMPLETE, the gap named; verify does not say "bit for bit" and exits 5."""
    cut = _rewritten(logged, tmp_path / "cut.mcap",
                     keep=lambda topic, m: not 500 <= m.get("cycle", -1) < 600)
    log = read_log(cut)
    assert not log.complete
    assert "jumps from cycle 499 to 600" in log.error
    code, out = _inspect_code(cut, capsys)
    assert code == EXIT_LOG_DAMAGED and "INCOMPLETE" in out
    assert main(["verify", str(cut)]) == EXIT_LOG_DAMAGED
    assert "INCOMPLETE" in capsys.readouterr().out


def test_the_last_cycles_removed_are_found_by_the_end_record(logged, tmp_path):
    cut = _rewritten(logged, tmp_path / "tail.mcap",
                     keep=lambda topic, m: m.get("cycle", 0) < 900 or topic == "/sim/outcome")
    log = read_log(cut)
    assert not log.complete and "holds 900 cycles, the end-of-run record says 1000" in log.error


def test_a_missing_end_record_is_a_cut_log(logged, tmp_path):
    cut = _rewritten(logged, tmp_path / "noend.mcap",
                     metadata=lambda name, rec: None if name == "run_end" else rec)
    log = read_log(cut)
    assert not log.complete and "no end-of-run record" in log.error


def test_a_cycle_that_is_not_an_integer_is_named(logged, tmp_path):
    from mcap.writer import Writer

    from telemetry.messages import SCHEMA_VERSION

    path = tmp_path / "crafted.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        schema = w.register_schema("thetad.Command", "jsonschema", b"{}")
        channel = w.register_channel("/fsw/command", "json", schema,
                                     {"schema_version": str(SCHEMA_VERSION)})
        w.add_metadata("run", {"scenario": "benchmark2d"})
        w.add_message(channel, 0, json.dumps({"cycle": "ten", "t_ns": 0}).encode(), 0)
        w.finish()
    log = read_log(path)
    assert not log.complete and "'ten'" in log.error


def test_a_chunk_of_unknown_compression_is_refused(logged, tmp_path):
    data = bytearray(logged.read_bytes())
    at = data.find(b"\x04\x00\x00\x00zstd")             # the first chunk's compression string
    assert at > 0
    data[at + 4:at + 8] = b"brot"
    path = tmp_path / "brot.mcap"
    path.write_bytes(bytes(data))
    log = read_log(path)
    assert not log.complete and "'brot'" in log.error


def test_an_interrupted_run_is_a_whole_file_marked_interrupted(tmp_path, capsys):
    """Ctrl-C (KeyboardInterrupt) mid-loop: the log is closed whole with its end record,
    ``interrupted`` at the cycle it reached; every reader calls it INCOMPLETE (exit 5)."""
    path = tmp_path / "run.mcap"

    def interrupt(done, total):
        if done >= 300:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_scenario(load_scenario("benchmark2d", SHORT), tmp_path / "gains.npz",
                     log_path=path, log_writer="inline", progress=interrupt)
    log = read_log(path)
    assert log.ending["status"] == "interrupted" and log.ending["reason"] == "SIGINT"
    cycles = int(log.ending["cycles"])
    assert 300 <= cycles < 1000 and len(log.messages["/fsw/command"]) == cycles
    assert not log.complete and f"interrupted at cycle {cycles}" in log.error
    code, out = _inspect_code(path, capsys)
    assert code == EXIT_LOG_DAMAGED and "the whole file of a run interrupted" in out
    assert main(["verify", str(path)]) == EXIT_LOG_DAMAGED


def test_random_byte_mutations_never_raise_anything_but_a_log_error(logged, tmp_path):
    """A byte-mutation fuzz of the reader (overwrites, insertions, deletions, truncations):
    every outcome is a LogError or a log marked incomplete, never another exception or a
    hang; and inspect's summary of what was recovered is built without an exception."""
    from replay.inspect_log import format_inspect, inspect_log

    data = logged.read_bytes()
    rng = np.random.default_rng(42)
    path = tmp_path / "fuzz.mcap"
    for trial in range(60):
        b = bytearray(data)
        for _ in range(int(rng.integers(1, 4))):
            pos = int(rng.integers(0, len(b)))
            kind = trial % 4
            if kind == 0:
                b[pos:pos + 8] = rng.integers(0, 256, 8).astype(np.uint8).tobytes()
            elif kind == 1:
                b[pos:pos] = rng.integers(0, 256, int(rng.integers(1, 64))).astype(
                    np.uint8).tobytes()
            elif kind == 2:
                del b[pos:pos + int(rng.integers(1, 64))]
            else:
                del b[pos:]
        path.write_bytes(bytes(b))
        try:
            log = read_log(path)
        except LogError:
            continue
        assert not log.complete
        format_inspect(inspect_log(log))


EVIL = '''from pathlib import Path
Path(__file__).with_suffix(".ran").write_text("the log's plant code ran")
from fsw.plants.benchmark2d import Benchmark2D as Plant
'''


@pytest.fixture()
def crafted(logged, tmp_path):
    """The 2-D log with its config and source pointing at a plant file that leaves a marker
    when imported (what a log someone sent could do), and a module plant spec beside it."""
    evil = tmp_path / "evil.py"
    evil.write_text(EVIL)

    def pointed(spec, sha=None):
        def edit(name, rec):
            if name != "run":
                return rec
            config = json.loads(rec["config"])
            config["plant"] = spec
            rec = {**rec, "config": json.dumps(config, sort_keys=True), "source": str(evil)}
            return {**rec, "plant_sha256": sha} if sha else rec
        return _rewritten(logged, tmp_path / f"crafted-{len(spec)}-{bool(sha)}.mcap",
                          metadata=edit)
    return evil, pointed


@pytest.mark.parametrize("command", [["verify"], ["replay", "--rrd", "OUT/x.rrd"],
                                     ["plot", "--out", "OUT/plots"]])
def test_reading_a_log_never_runs_the_plant_file_it_names(crafted, tmp_path, capsys, command):
    evil, pointed = crafted
    log = pointed(str(evil))
    argv = [a.replace("OUT", str(tmp_path)) for a in command]
    code = main([argv[0], str(log), *argv[1:]])
    err = capsys.readouterr().err
    assert not evil.with_suffix(".ran").exists()          # nothing of it ran
    if argv[0] != "plot":                                 # (plot draws what needs no plant)
        assert code == 2 and "--plant FILE" in err and "Traceback" not in err


def test_a_log_naming_a_module_plant_runs_nothing(crafted, tmp_path, capsys):
    evil, pointed = crafted
    log = pointed("antigravity:Plant")                    # importing it would open a browser
    assert main(["verify", str(log)]) == 2
    assert "user plant 'antigravity:Plant'" in capsys.readouterr().err
    import sys
    assert "antigravity" not in sys.modules


def test_a_given_plant_file_must_be_the_logged_one(crafted, tmp_path, capsys):
    evil, pointed = crafted
    log = pointed(str(evil), sha="0" * 64)
    assert main(["verify", str(log), "--plant", str(evil)]) == 2
    assert "is not the logged plant's" in capsys.readouterr().err
    assert not evil.with_suffix(".ran").exists()


def test_a_given_plant_file_keeps_the_class_the_log_names(tmp_path):
    """``--plant FILE`` replaces the logged path, not the class that flew (``file.py:Class``)."""
    from pathlib import Path

    from replay.log_scenario import scenario_of

    src = Path(__file__).resolve().parents[1] / "scenarios" / "van_der_pol.py"
    plant = tmp_path / "two.py"
    plant.write_text(src.read_text() + "\n\nclass Other(VanDerPol):\n    name = 'other'\n")
    log = tmp_path / "run.mcap"
    run_scenario(load_scenario(f"{plant}", {"tf": 0.2, "plant": f"{plant}:Other"}),
                 tmp_path / "g.npz", log_path=log, log_writer="inline")
    read = read_log(log)
    read.plant_file = plant
    assert scenario_of(read).plant.name == "other"


def test_a_user_plant_log_verifies_with_its_plant_file(tmp_path, capsys):
    from pathlib import Path

    plant = Path(__file__).resolve().parents[1] / "scenarios" / "van_der_pol.py"
    log = tmp_path / "run.mcap"
    run_scenario(load_scenario(str(plant), {"tf": 0.5}), tmp_path / "g.npz", log_path=log,
                 log_writer="inline")
    assert read_log(log).run["plant_sha256"]
    capsys.readouterr()
    assert main(["verify", str(log)]) == 2
    assert main(["verify", str(log), "--plant", str(plant)]) == 0
    assert "bit for bit" in capsys.readouterr().out


def test_a_log_with_a_vehicle_never_framed_is_not_verified_as_nothing(tmp_path):
    """A formation's log whose leader frames are gone: nothing can be re-executed, and verify
    says so by name instead of "0 commands of 0 cycles identical"."""
    from replay.verify import verify_log
    from sim.engine.formation_run import run_consensus

    log_path = tmp_path / "c.mcap"
    run_consensus(load_scenario("consensus", {"tf": 0.05}), tmp_path / "g.npz",
                  log_path=log_path)
    log = read_log(log_path)
    assert verify_log(log)[1] is None                    # whole, it verifies
    log.messages["/fsw/sensor"] = [m for m in log.messages["/fsw/sensor"]
                                   if m.get("vehicle") != "leader"]
    with pytest.raises(LogError, match=r"no cycle has every vehicle's frame.*\['leader'\]"):
        verify_log(log)

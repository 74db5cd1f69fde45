"""Read a thetad MCAP log back, complete or damaged, checking everything it says of itself.

The file is read in one pass (:func:`read_log`), every CRC validated; a damaged or truncated
one yields every record before the damage; :attr:`RunLog.complete` is True only for a whole
file whose cycles are all there and whose run completed (:attr:`RunLog.ending`).
"""

from __future__ import annotations

import json
import os
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.records import Attachment, Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from replay.log_errors import LogError
from telemetry.run_end import RUN_END


@dataclass
class RunLog:
    """A run's log: metadata, attachments, and thetad's (JSON) messages by topic, in file order;
    ``standard`` counts the standard Foxglove (protobuf) messages by topic."""

    path: Path
    metadata: dict[str, dict[str, str]]
    attachments: dict[str, bytes]
    messages: dict[str, list[dict[str, Any]]] = field(default_factory=lambda: defaultdict(list))
    schemas: dict[str, str] = field(default_factory=dict)
    versions: dict[str, str] = field(default_factory=dict)
    standard: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    complete: bool = True
    error: str = ""
    #: the user plant file to read the log with (``--plant FILE``), when its plant is not a
    #: built-in one (:mod:`replay.log_scenario`: a log's own plant path is never loaded)
    plant_file: Path | None = None
    #: the end-of-run record (``status``, ``reason``, ``cycles``: :mod:`telemetry.run_end`), or
    #: None (cut short, or a log from before the record)
    ending: dict[str, str] | None = None

    @property
    def run(self) -> dict[str, str]:
        """The ``run`` metadata record (configuration, gain-table hash, versions …)."""
        return self.metadata.get("run", {})

    def count(self) -> int:
        """Number of messages read (thetad's and the standard Foxglove ones)."""
        return sum(len(v) for v in self.messages.values()) + sum(self.standard.values())


#: Chunk compressions a thetad log may hold (the MCAP specification's: none, zstd, lz4).
KNOWN_COMPRESSIONS = ("", "zstd", "lz4")

#: The channels with one message a cycle of every vehicle they carry (cycles 0, 1, 2 …).
PER_CYCLE_TOPICS = ("/truth/state", "/fsw/sensor", "/fsw/command", "/fsw/terms", "/fsw/timing",
                    "/sim/cost")

#: The largest record accepted, bytes (a chunk: thetad writes ~0.1–2 MB ones; an attachment:
#: the gain table, 120 MB an orbit of J2 at 10 Hz): a length beyond it is damage, not a record.
RECORD_SIZE_LIMIT = 1 << 32


def read_log(path: str | os.PathLike[str]) -> RunLog:
    """Read every record of ``path`` in one pass, checking as it goes: every chunk's CRC and the
    data section's CRC, every chunk's compression, the closing footer and magic, then every
    per-cycle channel's cycles (contiguous from 0, as many as the end-of-run record says) and
    the end-of-run record itself (:mod:`telemetry.run_end`). A log that fails a check is read
    up to the damage and marked incomplete (:attr:`RunLog.complete` False, :attr:`RunLog.error`
    says why); one whose run did not complete is marked so too (:attr:`RunLog.ending`).

    Raises
    ------
    LogError
        When nothing of the file can be read as MCAP.
    """
    path = Path(path)
    log = RunLog(path, {}, {})
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    footer: Footer | None = None
    try:
        with open(path, "rb") as fh:
            reader = StreamReader(fh, emit_chunks=True, validate_crcs=True,
                                  record_size_limit=RECORD_SIZE_LIMIT)
            for record in reader.records:
                if isinstance(record, Chunk):
                    if record.compression not in KNOWN_COMPRESSIONS:
                        raise LogDamage(f"a chunk compressed with {record.compression!r}, which "
                                        f"no MCAP reader knows (damaged or crafted)")
                    for inner in breakup_chunk(record, validate_crc=True):
                        _take(log, inner, schemas, channels)
                else:
                    if isinstance(record, Footer):
                        footer = record
                    _take(log, record, schemas, channels)
    except OSError as exc:
        raise LogError(f"log '{path}': unreadable: {exc.strerror}") from exc
    except Exception as exc:   # any damage (mcap, zstd, JSON, CRC, struct errors): what is whole
        log.complete, log.error = False, damage_reason(exc)
    if "run" not in log.metadata and not log.messages:
        if log.error or not (log.metadata or log.standard or footer):
            raise LogError(f"log '{path}': no readable MCAP record ({log.error or 'empty'})")
        raise LogError(f"log '{path}': an MCAP file, but not a thetad run log (no run metadata, "
                       f"no thetad channel)")
    if log.complete and not footer:
        log.complete, log.error = False, damage_reason(EOFError())
    elif log.complete:
        _check_summary_crc(log, footer)
    _check_cycles(log)
    _check_ending(log)
    return _checked(log)


class LogDamage(Exception):
    """A record that reads but cannot be right (the reason is its text)."""


def _take(log: RunLog, record, schemas: dict, channels: dict) -> None:
    if isinstance(record, Message):
        channel = channels.get(record.channel_id)
        if channel is None:
            raise LogDamage(f"a message on channel {record.channel_id}, which the log never "
                            f"declared")
        _keep(log, schemas.get(channel.schema_id), channel, record)
    elif isinstance(record, Channel):
        channels[record.id] = record
    elif isinstance(record, Schema):
        schemas[record.id] = record
    elif isinstance(record, Metadata):
        log.metadata[record.name] = dict(record.metadata)
    elif isinstance(record, Attachment):
        log.attachments[record.name] = bytes(record.data)


def _check_summary_crc(log: RunLog, footer: Footer) -> None:
    """The summary section's CRC (the footer's ``summary_crc``: over the summary section and the
    footer up to that field), which the one-pass read does not otherwise cover."""
    import zlib

    if footer.summary_crc == 0 or footer.summary_start == 0:
        return
    size = log.path.stat().st_size
    end = size - 8 - 4               # the closing magic, then the footer's summary_crc field
    with open(log.path, "rb") as fh:
        fh.seek(footer.summary_start)
        crc = zlib.crc32(fh.read(max(0, end - footer.summary_start)))
    if crc != footer.summary_crc:
        _incomplete(log, f"a damaged summary section: its CRC {crc:#010x} does not match the "
                         f"footer's {footer.summary_crc:#010x}")


def _check_cycles(log: RunLog) -> None:
    """Every per-cycle channel holds cycles 0 … N−1 of each vehicle, in order, N the same for
    all (and the end-of-run record's, when there is one); the first gap or repeat makes the
    log incomplete, named."""
    ended = log.metadata.get(RUN_END, {})
    expected = ended.get("cycles")
    counts: dict[tuple[str, Any], int] = {}
    for topic in PER_CYCLE_TOPICS:
        nxt: dict[Any, int] = {}
        for m in log.messages.get(topic, []):
            vehicle, cycle = m.get("vehicle"), m.get("cycle")
            want = nxt.get(vehicle, 0)
            if isinstance(cycle, bool) or not isinstance(cycle, int) or cycle != want:
                who = f" ({vehicle})" if vehicle is not None else ""
                where = (f"starts at cycle {cycle!r}, not 0" if want == 0 else
                         f"jumps from cycle {want - 1} to {cycle!r}")
                _incomplete(log, f"channel {topic}{who} {where}: cycles are missing, repeated "
                                 f"or out of order")
                return
            nxt[vehicle] = want + 1
        counts.update({(topic, v): n for v, n in nxt.items()})
    if expected is not None and log.complete:
        short = [(t, v, n) for (t, v), n in counts.items() if str(n) != expected]
        if short:
            topic, vehicle, n = short[0]
            who = f" ({vehicle})" if vehicle is not None else ""
            _incomplete(log, f"channel {topic}{who} holds {n} cycles, the end-of-run record "
                             f"says {expected}: cycles are missing")


def _check_ending(log: RunLog) -> None:
    """The end-of-run record: a log that says it ends with one (``run.log_format``) and has
    none was cut short; one whose run did not complete says how it ended."""
    ended = log.metadata.get(RUN_END)
    if ended is not None:
        log.ending = dict(ended)
        if ended.get("status") != "completed" and log.complete:
            reason = ended.get("reason") or "no reason given"
            _incomplete(log, f"the run was {ended.get('status', 'ended')} at cycle "
                             f"{ended.get('cycles', '?')} ({reason})")
    elif log.run.get("log_format") is not None and log.complete:
        _incomplete(log, "it has no end-of-run record: the run never closed it (killed, or "
                         "the copy is cut)")


def _incomplete(log: RunLog, reason: str) -> None:
    log.complete = False
    log.error = log.error or reason


def _keep(log: RunLog, schema, channel, message) -> None:
    if channel.topic not in log.schemas:
        log.schemas[channel.topic] = schema.name if schema else ""
        if schema is not None and schema.name.startswith("thetad."):
            log.versions[channel.topic] = channel.metadata.get("schema_version", "")
    if channel.message_encoding == "json" and schema is not None and schema.name.startswith(
            "thetad."):
        value = json.loads(message.data)
        if not isinstance(value, dict):
            raise LogDamage(f"a message on {channel.topic} that is not a JSON object")
        for key in ("cycle", "t_ns"):
            if isinstance(value.get(key), bool) or not isinstance(value.get(key), int):
                raise LogDamage(f"a message on {channel.topic} whose '{key}' is "
                                f"{value.get(key)!r}, not an integer")
        log.messages[channel.topic].append(value)
    else:       # standard Foxglove messages (protobuf): for viewers; counted, not decoded
        log.standard[channel.topic] += 1


#: The ``run`` metadata entries that hold JSON objects (what every reader parses).
RUN_JSON_KEYS = ("config", "gain_table_meta", "gain_table_grid", "units", "goal_limits",
                 "numerics")


def _checked(log: RunLog) -> RunLog:
    """Refuse channels written with a schema version this reader does not know, and run
    metadata whose JSON entries are not JSON objects (a crafted or foreign file)."""
    from telemetry.messages import SCHEMA_VERSION

    for key in RUN_JSON_KEYS:
        if key in log.run:
            try:
                value = json.loads(log.run[key])
            except ValueError:
                value = None
            if not isinstance(value, dict):
                raise LogError(f"log '{log.path}': run metadata '{key}' is not a JSON object "
                               f"(a crafted or foreign file)")

    for topic, version in sorted(log.versions.items()):
        if version != str(SCHEMA_VERSION):
            raise LogError(f"log '{log.path}': channel {topic} has schema version {version!r}; "
                           f"this thetad reads version {SCHEMA_VERSION}")
    return log


def damage_reason(exc: BaseException) -> str:
    """A sentence for what stopped the reading of a damaged log."""
    name = type(exc).__name__
    text = str(exc).strip()
    if name == "EndOfFile" or isinstance(exc, EOFError):
        return ("the file ends inside a record: it was cut short (a crash, a full disk or an "
                "unfinished copy)")
    if "crc" in (name + text).lower():
        return f"a damaged record: its checksum does not match ({text or name})"
    if "zstd" in (name + text).lower() or "decompress" in (name + text).lower():
        return f"a damaged chunk: it does not decompress ({text or name})"
    return f"a damaged record ({name}{': ' + text if text else ''})"

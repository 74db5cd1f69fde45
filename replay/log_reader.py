"""Read a thetad MCAP log back, complete or damaged.

A complete file is read with the seeking reader (summary and attachments included). A truncated
or damaged one is read with the non-seeking reader, which yields every complete record and stops
at the torn one; :attr:`RunLog.complete` tells which case it was.
"""

from __future__ import annotations

import json
import os
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.reader import NonSeekingReader, make_reader

from replay.log_errors import LogError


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

    @property
    def run(self) -> dict[str, str]:
        """The ``run`` metadata record (configuration, gain-table hash, versions …)."""
        return self.metadata.get("run", {})

    def count(self) -> int:
        """Number of messages read (thetad's and the standard Foxglove ones)."""
        return sum(len(v) for v in self.messages.values()) + sum(self.standard.values())


def read_log(path: str | os.PathLike[str]) -> RunLog:
    """Read every complete record of ``path`` (see the module docstring).

    Raises
    ------
    LogError
        When nothing of the file can be read as MCAP.
    """
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            reader = make_reader(fh)
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            attachments = {a.name: bytes(a.data) for a in reader.iter_attachments()}
            log = RunLog(path, metadata, attachments)
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                _keep(log, schema, channel, message)
    except OSError as exc:
        raise LogError(f"log '{path}': unreadable: {exc.strerror}") from exc
    except Exception:       # any damage (mcap, zstd, JSON, struct errors): recover what is whole
        log = _recover(path)
    return _checked(log)


def _keep(log: RunLog, schema, channel, message) -> None:
    if channel.topic not in log.schemas:
        log.schemas[channel.topic] = schema.name if schema else ""
        if schema is not None and schema.name.startswith("thetad."):
            log.versions[channel.topic] = channel.metadata.get("schema_version", "")
    if channel.message_encoding == "json":
        log.messages[channel.topic].append(json.loads(message.data))
    else:       # standard Foxglove messages (protobuf): for viewers; counted, not decoded
        log.standard[channel.topic] += 1


def _checked(log: RunLog) -> RunLog:
    """Refuse channels written with a schema version this reader does not know."""
    from telemetry.messages import SCHEMA_VERSION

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


def _recover(path: Path) -> RunLog:
    log = RunLog(path, {}, {}, complete=False)

    def scan(method: str, keep) -> None:
        with open(path, "rb") as fh:
            try:
                for item in getattr(NonSeekingReader(fh), method)(**(
                        {"log_time_order": False} if method == "iter_messages" else {})):
                    keep(item)
            except Exception as exc:        # the first damaged record ends the scan
                log.error = log.error or damage_reason(exc)

    scan("iter_metadata", lambda m: log.metadata.__setitem__(m.name, dict(m.metadata)))
    scan("iter_attachments", lambda a: log.attachments.__setitem__(a.name, bytes(a.data)))

    scan("iter_messages", lambda item: _keep(log, *item))
    if not log.messages and not log.metadata:
        raise LogError(f"log '{path}': no readable MCAP record ({log.error or 'empty'})")
    return log

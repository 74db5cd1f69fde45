"""MCAP sink: every telemetry message to a zstd-chunked MCAP file, written off the flight path.

Messages are serialized (strict JSON, :mod:`telemetry.jsonsafe`) and written by the caller's
thread *after* the cycle's control step, never inside it. A writer thread was tried first: with
the GIL it preempts the control step and doubled its measured median on the 2-D benchmark
(11.5 → 25 µs), so writing happens in the cycle's slack instead. The file is flushed (the current
chunk closed) every ``flush_every`` cycles, so a hard crash loses at most that window.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from telemetry.jsonsafe import encode_message
from telemetry.messages import ALL_TYPES, SCHEMA_VERSION, MessageType

class LogWriteError(RuntimeError):
    """Writing the log failed mid-run (disk full, file too large, I/O error). The sink closes
    the file without its summary section; everything flushed before reads back (recovery)."""


class McapSink:
    """Write telemetry messages to ``path``.

    Parameters
    ----------
    path : path-like
        Output file; its folder must be writable (checked at construction, before any run).
    metadata : dict of str → dict of str
        MCAP metadata records (e.g. ``run`` = configuration, gain-table hash, version …).
    flush_every : int
        Close the current chunk every this many cycles (≥ 1).
    epoch_ns : int
        The log-time origin, ns since the Unix epoch: a message at simulation time t (its
        ``t_ns`` field) is logged at ``epoch_ns + t`` (so viewers show a real date, not 1970).
    """

    def __init__(self, path: str | os.PathLike[str], metadata: dict[str, dict[str, str]],
                 flush_every: int = 100, epoch_ns: int = 0) -> None:
        self.epoch_ns = int(epoch_ns)
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "wb")
        self._writer = Writer(self._fh, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="thetad")
        self._channels: dict[str, int] = {}
        self._foreign_schemas: dict[str, int] = {}
        for mtype in ALL_TYPES:
            schema_id = self._writer.register_schema(mtype.name, "jsonschema", mtype.schema_json())
            self._channels[mtype.topic] = self._writer.register_channel(
                mtype.topic, "json", schema_id, {"schema_version": str(SCHEMA_VERSION)})
        for name, record in metadata.items():
            self._writer.add_metadata(name, {k: str(v) for k, v in record.items()})
        self.flush_every = max(1, int(flush_every))
        self.messages = 0
        self._last_flush_cycle = 0
        self._closed = False

    def add_foreign_channel(self, ftype, topic: str) -> None:
        """Register a channel with a well-known (Foxglove) schema under ``topic``."""
        if ftype.name not in self._foreign_schemas:
            self._foreign_schemas[ftype.name] = self._writer.register_schema(
                ftype.name, "jsonschema", ftype.schema_json())
        self._channels[topic] = self._writer.register_channel(
            topic, "json", self._foreign_schemas[ftype.name])

    def _failed(self, exc: OSError, cycle: int) -> LogWriteError:
        self._closed = True
        try:
            self._fh.close()
        except OSError:
            pass
        return LogWriteError(f"MCAP log '{self.path}': writing failed at cycle {cycle} "
                             f"({exc.strerror or exc}); the run was stopped; the log reads back "
                             f"up to cycle {self._last_flush_cycle} (the last flush)")

    def publish_raw(self, topic: str, cycle: int, t_ns: int, payload: dict[str, Any]) -> None:
        """Write a message on a foreign-schema channel exactly as given (no cycle/t_ns fields)."""
        try:
            stamp = self.epoch_ns + int(t_ns)
            self._writer.add_message(self._channels[topic], log_time=stamp,
                                     data=encode_message(payload), publish_time=stamp,
                                     sequence=int(cycle))
        except OSError as exc:
            raise self._failed(exc, cycle) from exc
        self.messages += 1

    def attach(self, name: str, data: bytes, media_type: str = "application/octet-stream") -> None:
        """Store a file (e.g. the gain table the flight software booted from) in the log."""
        try:
            self._writer.add_attachment(create_time=0, log_time=0, name=name,
                                        media_type=media_type, data=data)
        except OSError as exc:
            raise self._failed(exc, 0) from exc

    def publish(self, mtype: MessageType, cycle: int, t_ns: int, payload: dict[str, Any]) -> None:
        """Serialize and write one message (log time = ``t_ns``, sequence = ``cycle``)."""
        if self._closed:
            raise LogWriteError(f"MCAP log '{self.path}': already closed")
        data = encode_message({"cycle": int(cycle), "t_ns": int(t_ns), **payload})
        try:
            stamp = self.epoch_ns + int(t_ns)
            self._writer.add_message(self._channels[mtype.topic], log_time=stamp, data=data,
                                     publish_time=stamp, sequence=int(cycle))
            self.messages += 1
            if cycle - self._last_flush_cycle >= self.flush_every:
                self._writer.flush()
                self._fh.flush()
                self._last_flush_cycle = int(cycle)
        except OSError as exc:
            raise self._failed(exc, cycle) from exc

    def close(self) -> None:
        """Write the summary section and close the file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        except OSError as exc:
            raise self._failed(exc, self._last_flush_cycle) from exc
        finally:
            try:
                self._fh.close()
            except OSError:
                pass

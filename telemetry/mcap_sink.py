"""MCAP sink: every telemetry message to a zstd-chunked MCAP file, written off the flight path.

The writer is the Foxglove SDK's (compiled; one private context per sink, so several logs can be
written by one process). thetad's own messages are strict JSON (:mod:`telemetry.jsonsafe`) on
``jsonschema`` channels; orbit scenarios add the standard Foxglove types (``foxglove.FrameTransforms``
on ``/tf``, ``foxglove.PoseInFrame`` on ``/poses/<body>``), protobuf-encoded by the SDK.

Messages are serialized and written by the caller's thread *after* the cycle's control step,
never inside it. A writer thread would, with the GIL, preempt the control step and lengthen it,
so writing happens in the cycle's slack instead. The file is flushed (the current chunk closed
and written) every ``flush_every`` cycles, so a hard crash loses at most that window; a write
that fails is seen at the next flush at the latest, and everything up to the previous flush
reads back.

MCAP fields: log time = ``epoch_ns`` + the exact integer simulation time in ns; publish time =
log time; sequence = the message's number on its channel (1, 2, …). The cycle is the ``cycle``
field of every thetad message.
"""

from __future__ import annotations

import errno
import os
import resource
from pathlib import Path
from typing import Any, Mapping, Sequence

import foxglove
from foxglove.mcap import MCAPWriteOptions
from foxglove.messages import (FrameTransform, FrameTransforms, Pose, PoseInFrame, Quaternion,
                               Timestamp, Vector3)

from telemetry.jsonsafe import encode_finite, encode_message
from telemetry.log_errors import LogWriteError
from telemetry.messages import ALL_TYPES, SCHEMA_VERSION, MessageType
from telemetry.run_end import RUN_END

#: the frame every body's pose is given in (orbit scenarios)
BODY_FRAME = "eci"


class McapSink:
    """Write telemetry messages to ``path``.

    Parameters
    ----------
    path : path-like
        Output file (replaced if it exists); its folder is created.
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
        self._context = foxglove.Context()
        # zstd level 1 on this thread: deterministic, and the fastest level (the files are no larger)
        options = MCAPWriteOptions(profile="", compression_level=1, compression_threads=0)
        try:
            self._writer = foxglove.open_mcap(self.path, allow_overwrite=True,
                                              context=self._context, writer_options=options)
        except Exception as exc:    # the SDK reports I/O failures as RuntimeError
            raise LogWriteError(f"MCAP log '{self.path}': cannot be created ({exc})") from exc
        # the channels stay referenced for the sink's life (the log calls below use them)
        self._channels: dict[str, foxglove.Channel] = {}
        for mtype in ALL_TYPES:
            self._channels[mtype.topic] = foxglove.Channel(
                mtype.topic, message_encoding="json",
                schema=foxglove.Schema(name=mtype.name, encoding="jsonschema",
                                       data=mtype.schema_json()),
                metadata={"schema_version": str(SCHEMA_VERSION)}, context=self._context)
        # the SDK's compiled channel takes (bytes, log_time): its Python wrapper only re-checks
        # the type of what thetad has already encoded (a cost on every message, skipped here)
        self._log = {topic: channel.base.log for topic, channel in self._channels.items()}
        for name, record in metadata.items():
            self._writer.write_metadata(name, {k: str(v) for k, v in record.items()})
        self._bodies: tuple[str, ...] = ()
        self.flush_every = max(1, int(flush_every))
        self.messages = 0
        self._last_flush_cycle = 0
        self._closed = False

    # -- thetad messages -------------------------------------------------------------------------

    def publish(self, mtype: MessageType, cycle: int, t_ns: int, payload: dict[str, Any],
                vehicle: str | None = None) -> None:
        """Serialize and write one message (log time = ``epoch_ns + t_ns``); ``vehicle`` names
        the vehicle in multi-vehicle runs."""
        head = {"cycle": int(cycle), "t_ns": int(t_ns)}
        if vehicle is not None:
            head["vehicle"] = vehicle
        self.write(mtype.topic, int(cycle), int(t_ns), {**head, **payload})

    def write(self, topic: str, cycle: int, t_ns: int, message: dict[str, Any]) -> None:
        """Serialize and write one message that carries its head already (``cycle``,
        ``t_ns`` and, in multi-vehicle runs, ``vehicle``, in that order, then the payload):
        :meth:`publish` without building the message twice (``cycle``, ``t_ns``: ints)."""
        self.write_cycle(cycle, t_ns, ((topic, message),))

    def write_cycle(self, cycle: int, t_ns: int,
                    messages: Sequence[tuple[str, dict[str, Any]]],
                    finite: bool = False) -> None:
        """Serialize and write, in order, messages of cycle ``cycle`` at simulation time
        ``t_ns`` that carry their head already (:meth:`write`): (topic, message) pairs. One
        call a cycle: the checks and the flush cadence are paid once, not per message.
        ``finite``: the caller has checked that every float in them is finite and every key a
        string (:func:`telemetry.jsonsafe.encode_finite`; the same bytes)."""
        if self._closed:
            raise LogWriteError(f"MCAP log '{self.path}': already closed")
        log, log_time = self._log, self.epoch_ns + t_ns
        encode = encode_finite if finite else encode_message
        for topic, message in messages:
            log[topic](encode(message), log_time)
        self.messages += len(messages)
        if cycle - self._last_flush_cycle >= self.flush_every:
            self.flush(cycle)

    # -- standard Foxglove messages (orbit scenarios) --------------------------------------------

    def register_bodies(self, bodies: Sequence[str]) -> None:
        """Add ``/tf`` (foxglove.FrameTransforms: each body's frame in ECI) and
        ``/poses/<body>`` (foxglove.PoseInFrame) for these bodies.

        The channels are the SDK's plain channels with the types' own protobuf schemas, written
        with each message's own ``encode()``: the file is the typed channels' to the byte
        (tested), and a message costs less than through a typed channel's ``log``."""
        self._bodies = tuple(bodies)

        def protobuf_log(topic: str, message_type: Any):
            self._channels[topic] = channel = foxglove.Channel(
                topic, message_encoding="protobuf", schema=message_type.get_schema(),
                context=self._context)
            return channel.base.log

        self._log_tf = protobuf_log("/tf", FrameTransforms)
        self._log_pose = {b: protobuf_log(f"/poses/{b}", PoseInFrame) for b in self._bodies}
        self._identity = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)

    def publish_bodies(self, t_ns: int, positions_km: Mapping[str, Sequence[float]]) -> None:
        """Write every registered body's ECI position (km) at simulation time ``t_ns``."""
        stamp_ns = self.epoch_ns + int(t_ns)
        stamp = Timestamp(*divmod(stamp_ns, 1_000_000_000))        # (sec, nsec)
        transforms = []
        for body in self._bodies:
            x, y, z = positions_km[body]
            at = Vector3(x=x, y=y, z=z)
            transforms.append(FrameTransform(timestamp=stamp, parent_frame_id=BODY_FRAME,
                                             child_frame_id=body, translation=at,
                                             rotation=self._identity))
            pose = PoseInFrame(timestamp=stamp, frame_id=BODY_FRAME,
                               pose=Pose(position=at, orientation=self._identity))
            self._log_pose[body](pose.encode(), stamp_ns)
        self._log_tf(FrameTransforms(transforms=transforms).encode(), stamp_ns)
        self.messages += 1 + len(self._bodies)

    # -- files -----------------------------------------------------------------------------------

    def attach(self, name: str, data: bytes, media_type: str = "application/octet-stream") -> None:
        """Store a file (e.g. the gain table the flight software booted from) in the log."""
        try:
            self._writer.attach(log_time=0, create_time=0, name=name, media_type=media_type,
                                data=data)
        except RuntimeError as exc:
            raise self._failed(exc, 0) from exc

    def flush(self, cycle: int) -> None:
        """Close the current chunk and write it out (the crash window ends here)."""
        try:
            self._writer.flush()
        except RuntimeError as exc:
            raise self._failed(exc, cycle) from exc
        self._last_flush_cycle = int(cycle)

    def close(self, ending: Mapping[str, Any] | None = None) -> None:
        """Write the end-of-run record (``ending``: how the run ended, the ``run_end``
        metadata record of :mod:`telemetry.run_end`), then the summary section, and close the
        file (idempotent). Without ``ending`` the file has no end-of-run record: readers call it
        incomplete."""
        if self._closed:
            return
        self._closed = True
        try:
            if ending is not None:
                self._writer.write_metadata(RUN_END, {k: str(v) for k, v in ending.items()})
            self._writer.close()
        except RuntimeError as exc:
            raise self._failed(exc, self._last_flush_cycle, closing=True) from exc

    def _failed(self, exc: Exception, cycle: int, closing: bool = False) -> LogWriteError:
        self._closed = True
        if not closing:
            try:
                self._writer.close()
            except RuntimeError:
                pass
        return LogWriteError(f"MCAP log '{self.path}': writing failed at cycle {cycle} "
                             f"({_write_failure_reason(self.path, exc)}); the run was stopped; "
                             f"the log reads back up to cycle {self._last_flush_cycle} "
                             f"(the last flush)")


def _write_failure_reason(path: Path, exc: Exception) -> str:
    """Why a write failed, in words: the SDK reports only "I/O error", so the usual causes are
    checked (the process's file-size limit, a full file system) before falling back to its text."""
    try:
        size = path.stat().st_size
        soft, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
        if soft != resource.RLIM_INFINITY and size >= soft - (1 << 16):
            return f"{os.strerror(errno.EFBIG)}: the process's file-size limit is {soft} bytes"
        fs = os.statvfs(path.parent)
        if fs.f_bavail * fs.f_frsize < (1 << 20):
            return os.strerror(errno.ENOSPC)
    except OSError:
        pass
    return str(exc).removeprefix("FoxgloveError: ")

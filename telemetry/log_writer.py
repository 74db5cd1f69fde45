"""The run's MCAP log, written in this process or by a log-writer process on the other core.

Serializing a cycle's messages (JSON, Foxglove protobuf, zstd) is interpreted work that weighs
as much a cycle as the truth and the flight software together on the larger scenarios. On
a machine with a second core that work need not be on the flight loop's: :class:`ProcessLog`
hands the loop's rows (:class:`~telemetry.cycle_rows.CycleRow`) to a child Python process that
owns the file, every :data:`HAND_OVER_CYCLES` cycles (or every flush window, when shorter),
pickled through a pipe; the loop's own cost is building the rows. Where the run keeps its cycles
in columns already (the engine's tracks, the executives' cycle logs), the loop hands windows of
those columns instead (:meth:`ProcessLog.columns`; the child reads them back into the same
rows, :func:`~telemetry.cycle_rows.rows_of_columns`): nothing a cycle in the loop but the
window's count, instead of a row built for every vehicle and cycle. :class:`InlineLog` writes in
the caller's thread (the reference path, and the HIL flight process's). Both run the same
:class:`~telemetry.cycle_rows.CycleMessages` over the same
:class:`~telemetry.mcap_sink.McapSink` with the same flush cadence, so both write the same bytes
(a run flown on an estimator: the same messages, its ``/fsw/estimate`` ones handed over cycle by
cycle ahead of the process's column windows, so placed otherwise in the file).

The child's contract:

- It flushes a chunk every ``flush_every`` cycles, like the in-process log, and it is handed the
  rows at least once a window: a run killed hard (SIGKILL) loses at most one flush window.
  When the loop's process dies, the child writes what it was handed, flushes, and exits
  without the summary section (the log reads back as incomplete, as an in-process log killed
  after a flush).
- A write that fails (disk full, file-size limit) is reported on the child's status pipe; the
  loop's next hand-over raises :class:`~telemetry.log_errors.LogWriteError` with the child's words.
- :meth:`ProcessLog.settle` waits until the child has written everything handed to it: the run
  calls it before it stops the loop's clock, so ``loop_wall_s`` includes a writer that fell behind.
- The child ignores SIGINT (Ctrl-C reaches the loop, which then closes the log normally).
"""

from __future__ import annotations

import gc
import os
import pickle
import select
import struct
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any, NamedTuple

from telemetry.cycle_rows import (CycleMessages, CycleRow, VehicleNames, rows_of_columns,
                                  window_finite)
from telemetry.log_errors import LogWriteError
from telemetry.messages import EVENT
from telemetry.signals import deferred

_HEADER = struct.Struct("<Q")       # the byte length of the pickled item list that follows
# on the work pipe, rows are plain tuples in CycleRow's order (cheaper to pickle than the named
# tuple), led by the vehicle (a str or None); every other item is led by an int tag
_EVENT, _OUTCOME, _SETTLE, _CLOSE, _COLUMNS, _ESTIMATE = 1, 2, 3, 4, 5, 6
#: what the child says unasked: ``ready`` once its imports are done (before its first spec),
#: ``opened`` once it has opened a log
_READY = "ready"
_UNASKED = (_READY, "opened")
#: the loop hands its rows to the child every this many cycles (or every flush window, when
#: shorter: by default the flush window, 100 cycles, so that a run killed hard still loses at
#: most one flush window): the child writes while the loop runs. A run of known length hands
#: its last window's worth of cycles over in fifths (``sim.engine.log_rows.ColumnWindow``), so
#: what the child still has to write after the last cycle, which the loop waits for
#: (``settle``), is a fifth of a window. Windows of 100 cycles load the loop less than windows
#: of 25 on every scenario (docs/performance.md, docs/telemetry.md).
HAND_OVER_CYCLES = 100


class LogSpec(NamedTuple):
    """Everything the log is opened with (picklable: it is sent to the log-writer process)."""

    path: str
    #: MCAP metadata records (``run`` …)
    metadata: dict[str, dict[str, str]]
    flush_every: int
    epoch_ns: int
    #: files stored in the log: (name in the log, path on disk) — the gain table
    attachments: tuple[tuple[str, str], ...]
    vehicles: tuple[VehicleNames, ...]


class InlineLog:
    """The log written in the caller's thread."""

    def __init__(self, spec: LogSpec) -> None:
        from telemetry.mcap_sink import McapSink   # the SDK: only where the file is written

        self.path = Path(spec.path)
        self.sink = McapSink(self.path, spec.metadata, spec.flush_every, spec.epoch_ns)
        try:
            for name, file in spec.attachments:
                try:
                    data = Path(file).read_bytes()
                except OSError as exc:
                    raise LogWriteError(f"MCAP log '{self.path}': cannot attach {name} from "
                                        f"'{file}' ({exc.strerror or exc})") from None
                self.sink.attach(name, data)
            self._vehicles = {v.vehicle: CycleMessages(self.sink, v) for v in spec.vehicles}
            self._last_k = -1               # the last row's cycle (-1: none yet)
        except BaseException:
            self.sink.close()
            raise

    def row(self, r: CycleRow | tuple) -> None:
        """One vehicle's cycle (a :class:`CycleRow`, or a plain tuple in its order)."""
        self._vehicles[r[0]].row(r)
        self._last_k = r[1]

    def event(self, vehicle: str | None, k: int, t_ns: int, kind: str, detail: str) -> None:
        """An event of one vehicle's, or of the run's (``vehicle`` None in a multi-vehicle run)."""
        if vehicle in self._vehicles:
            self._vehicles[vehicle].event(k, t_ns, kind, detail)
        else:
            self.sink.publish(EVENT, k, t_ns, {"kind": kind, "detail": detail})

    def outcome(self, vehicle: str | None, k: int, t_ns: int, summary: dict) -> None:
        """A vehicle's outcome (once, at the end)."""
        self._vehicles[vehicle].outcome(k, t_ns, summary)

    def estimate(self, vehicle: str | None, k: int, t_ns: int, x: list, P: list,
                 innovation: list, updated: bool) -> None:
        """A vehicle's estimate of cycle ``k`` (:meth:`CycleMessages.estimate`)."""
        self._vehicles[vehicle].estimate(k, t_ns, x, P, innovation, updated)

    def columns(self, window: dict) -> None:
        """The rows of a column window (:func:`~telemetry.cycle_rows.rows_of_columns`)."""
        rows, vehicles = rows_of_columns(window), self._vehicles
        finite = True if window_finite(window) else None      # else each row checks its own
        for r in rows:                  # (:meth:`row`, one call less a row)
            vehicles[r[0]].row(r, finite)
        if rows:
            self._last_k = rows[-1][1]

    def settle(self) -> None:
        """Everything handed over is written (nothing to wait for here)."""

    def close(self, ending: dict[str, Any] | None = None) -> dict[str, Any]:
        """Write the end-of-run record (``ending``: :func:`telemetry.run_end.ending`, with the
        cycles written added), the summary section, and close the file; what the run summary's
        ``log`` gets. Without ``ending`` the log reads back as incomplete."""
        record = None if ending is None else {**ending, "cycles": self._last_k + 1}
        self.sink.close(record)
        return {"path": str(self.path), "messages": self.sink.messages,
                "bytes": self.path.stat().st_size,
                **({"ended": record["status"]} if record else {})}

    def abandon(self) -> None:
        """The loop's process is going away unexpectedly: write what was handed over, without
        the summary section (the file reads back as incomplete)."""
        self.sink.flush(max(self._last_k, 0))


def _start_writer() -> subprocess.Popen:
    """A log-writer process, importing while the caller goes on; it waits for its spec."""
    here = str(Path(__file__).resolve().parent.parent)          # the folder holding telemetry/
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (here, env.get("PYTHONPATH")) if p)
    # its own session: signals meant for the terminal's foreground group (Ctrl-C, a closed
    # terminal's SIGHUP) reach the loop, which then closes the log; the child ends with its pipe
    proc = subprocess.Popen([sys.executable, "-m", "telemetry.log_process"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env,
                            start_new_session=True)
    _widen(proc.stdin.fileno())
    return proc


def _widen(fd: int) -> None:
    """Give the work pipe the largest buffer the system allows (Linux ``F_SETPIPE_SZ``, up to
    ``/proc/sys/fs/pipe-max-size``, 1 MiB by default: ~4000 cycles of the 2-D benchmark's rows),
    so that the loop does not wait while the child's interpreter starts. What is in the pipe
    survives the loop's process: the child still reads it after a crash."""
    try:
        import fcntl

        with open("/proc/sys/fs/pipe-max-size", encoding="ascii") as fh:
            size = min(int(fh.read()), 16 << 20)
        fcntl.fcntl(fd, fcntl.F_SETPIPE_SZ, size)
    except (ImportError, AttributeError, OSError, ValueError):
        pass                                # the default buffer: only slower to start


_spare: subprocess.Popen | None = None
#: the spare's start is paid: it said it is ready (imports done) or has written a log, and waits
_spare_warm = False
_spare_lock = threading.Lock()
#: the writer process needs POSIX pipes (poll on a pipe, sessions): elsewhere logs are inline
SUPPORTED = os.name == "posix"


def prestart_writer() -> None:
    """Start a log-writer process now (its interpreter's start is paid on the other core),
    for the next :class:`ProcessLog` of this process to take: call it before the work that
    precedes the log (the gain-table design). One spare at most; an unused one ends with the
    process (it exits when its pipe closes)."""
    global _spare, _spare_warm
    if not SUPPORTED:
        return
    with _spare_lock:
        if _spare is None or _spare.poll() is not None:
            _spare_warm = False
            try:
                _spare = _start_writer()
            except OSError:
                _spare = None               # ProcessLog will try again and say why


def writer_waiting() -> bool:
    """Whether a log-writer process whose start is paid waits for the next log (one started
    early enough, :func:`prestart_writer`, that has said it is ready, or one that has written
    a log of this process already): even a short run's log is cheaper on it than inline."""
    global _spare_warm
    with _spare_lock:
        if _spare is None or _spare.poll() is not None:
            return False
        if not _spare_warm:
            _spare_warm = _said_ready(_spare)
        return _spare_warm


def _said_ready(proc: subprocess.Popen) -> bool:
    """Whether a fresh writer has said ``ready`` (read here without waiting: its one unasked
    word before a spec, a few bytes, is whole in the pipe once it is there at all)."""
    fd = proc.stdout.fileno()
    said = select.poll()
    said.register(fd, select.POLLIN | select.POLLHUP)
    if not said.poll(0):
        return False
    reply = _receive(fd)
    return reply is not None and reply[0] == _READY


def _take_writer() -> subprocess.Popen:
    global _spare, _spare_warm
    with _spare_lock:
        proc, _spare, _spare_warm = _spare, None, False
    if proc is not None and proc.poll() is None:
        return proc
    return _start_writer()


class ProcessLog:
    """The log written by a child process (module docstring); the same calls as
    :class:`InlineLog`. The child (the spare of :func:`prestart_writer`, one a closed log left
    waiting, or a new one) opens the file while the caller goes on; an error it meets is raised at the first hand-over
    after it. A hand-over waits only when the pipe's buffer is full (the child has fallen a
    buffer behind): nothing handed over waits in this process's memory, where a crash would
    lose it."""

    def __init__(self, spec: LogSpec) -> None:
        self.path = Path(spec.path)
        #: rows go over every this many cycles: HAND_OVER_CYCLES, or the flush window when
        #: shorter (a caller that hands over column windows cuts them at this cadence too)
        self.hand_over_every = min(spec.flush_every, HAND_OVER_CYCLES)
        self._pending: list[Any] = []
        self._sent_cycle = 0
        self._closed = False
        self._broken = False        # a hand-over was interrupted: the pipe may hold half a frame
        if not SUPPORTED:
            raise LogWriteError(f"MCAP log '{self.path}': the log-writer process needs a POSIX "
                                f"system; use the inline writer (--log-writer inline)")
        try:
            self._proc = _take_writer()
        except OSError as exc:
            raise LogWriteError(f"MCAP log '{self.path}': cannot start the log-writer process "
                                f"({exc.strerror or exc})") from None
        self._status = self._proc.stdout.fileno()       # read unbuffered (poll sees it all)
        self._work = self._proc.stdin.fileno()          # written unbuffered (_send)
        self._said = select.poll()
        self._said.register(self._status, select.POLLIN | select.POLLHUP)
        self._send([spec])

    def row(self, r: CycleRow | tuple) -> None:
        if self._closed:
            raise self._after_close()
        r = tuple(r)                    # (a plain tuple already: the engine's rows)
        self._pending.append(r)
        k = r[1]
        if k - self._sent_cycle >= self.hand_over_every:
            self._sent_cycle = k
            self._hand_over()

    def columns(self, window: dict) -> None:
        """A column window (:func:`~telemetry.cycle_rows.rows_of_columns`), handed over now:
        its caller keeps the cadence (a window at most every flush window)."""
        if self._closed:
            raise self._after_close()
        self._pending.append((_COLUMNS, window))
        if not self._broken:            # after an interrupted hand-over no frame may follow
            self._hand_over()

    def event(self, vehicle: str | None, k: int, t_ns: int, kind: str, detail: str) -> None:
        if self._closed:
            raise self._after_close()
        self._pending.append((_EVENT, vehicle, k, t_ns, kind, detail))

    def outcome(self, vehicle: str | None, k: int, t_ns: int, summary: dict) -> None:
        if self._closed:
            raise self._after_close()
        self._pending.append((_OUTCOME, vehicle, k, t_ns, summary))

    def estimate(self, vehicle: str | None, k: int, t_ns: int, x: list, P: list,
                 innovation: list, updated: bool) -> None:
        if self._closed:
            raise self._after_close()
        self._pending.append((_ESTIMATE, vehicle, k, t_ns, x, P, innovation, updated))

    def _after_close(self) -> LogWriteError:
        """A write to a closed log: refused here (its child may be writing another log now)."""
        return LogWriteError(f"MCAP log '{self.path}': written to after it was closed")

    def settle(self) -> None:
        if self._closed:
            return
        self._pending.append((_SETTLE,))
        self._hand_over()
        self._expect("settled")

    def close(self, ending: dict[str, Any] | None = None) -> dict[str, Any]:
        if self._closed:
            return {}
        if self._broken:            # the child writes what it was handed, without the summary
            self._closed = True
            self._end()
            return {}
        self._pending.append((_CLOSE, ending))
        self._hand_over()
        info = self._expect("closed")
        self._closed = True
        self._release()
        return info

    def _release(self) -> None:
        """After a clean close: the child waits for its next log, so it becomes this process's
        spare (the next run's log costs no start-up: a sweep's, a campaign's, a bench's), unless
        there is one already; then it is ended."""
        global _spare, _spare_warm
        with _spare_lock:
            keep = (_spare is None or _spare.poll() is not None) and self._proc.poll() is None
            if keep:
                _spare, _spare_warm = self._proc, True
        if not keep:
            self._end()

    def _end(self) -> None:
        """Close both pipes and reap the child (it ends when its work pipe closes)."""
        for stream in (self._proc.stdin, self._proc.stdout):
            try:
                stream.close()
            except OSError:
                pass
        self._proc.wait()

    # -- the pipes -------------------------------------------------------------------------------

    def _hand_over(self) -> None:
        # a Ctrl-C waits until the exchange and its frame are whole (raised on leaving, with the
        # pipe in order: the log is then closed normally, marked interrupted)
        with deferred():
            try:
                while self._said.poll(0):                  # the child said something unasked
                    reply = _receive(self._status)
                    if reply is None or reply[0] not in _UNASKED:
                        raise self._failure(reply)
                items, self._pending = self._pending, []
                self._send(items)
            except LogWriteError:
                raise
            except BaseException:   # a failure mid-frame: no further frame may follow this one
                self._broken = True
                raise

    def _send(self, items: list[Any]) -> None:
        """Frame ``items`` onto the work pipe: the header and the payload in one system call
        (the child, blocked reading, wakes once a frame), the rest of a write a signal cut
        short after it."""
        payload = pickle.dumps(items, protocol=pickle.HIGHEST_PROTOCOL)
        head = _HEADER.pack(len(payload))
        try:
            sent = os.writev(self._work, (head, payload))
            if sent < len(head) + len(payload):
                rest = memoryview(head + payload)[sent:]
                while rest:
                    rest = rest[os.write(self._work, rest):]
        except OSError:                 # BrokenPipeError: the child is gone
            raise self._failure(_receive(self._status)) from None

    def _expect(self, word: str) -> Any:
        """The child's next reply, which must be ``word``; what it says unasked (``ready``,
        ``opened``) is passed over on the way."""
        reply = _receive(self._status)
        while reply is not None and reply[0] in _UNASKED:
            reply = _receive(self._status)
        if reply is None or reply[0] != word:
            raise self._failure(reply)
        return reply[1] if len(reply) > 1 else None

    def _failure(self, reply: Any) -> LogWriteError:
        self._closed = True
        self._end()
        code = self._proc.returncode
        if reply is not None and reply[0] == "error":
            return LogWriteError(reply[1])
        return LogWriteError(f"MCAP log '{self.path}': the log-writer process ended unexpectedly "
                             f"(exit code {code})")


#: the values of the ``log_writer`` setting
WRITERS = ("process", "inline")


def open_log(spec: LogSpec, writer: str = "process") -> InlineLog | ProcessLog:
    """The log, written by a child process (``"process"``) or in this thread (``"inline"``)."""
    if writer == "process":
        return ProcessLog(spec)
    if writer == "inline":
        return InlineLog(spec)
    raise ValueError(f"log writer {writer!r}: expected 'process' or 'inline'")


def _read_exact(fd: int, size: int) -> bytes:
    parts, left = [], size
    while left:
        part = os.read(fd, left)
        if not part:
            break
        parts.append(part)
        left -= len(part)
    return b"".join(parts)


def _receive(fd: int) -> Any:
    """One pickled message from the pipe ``fd``, read unbuffered (None at end of file)."""
    head = _read_exact(fd, _HEADER.size)
    if len(head) < _HEADER.size:
        return None
    (size,) = _HEADER.unpack(head)
    payload = _read_exact(fd, size)
    return pickle.loads(payload) if len(payload) == size else None


def _reply(stream, *message: Any) -> None:
    """Answer the loop's process; when it is gone, the rest of what it handed over is still
    written (its end of the work pipe tells the child when to stop)."""
    payload = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    try:
        stream.write(_HEADER.pack(len(payload)) + payload)
        stream.flush()
    except OSError:                      # BrokenPipeError: nobody reads the replies any more
        pass


def serve() -> int:
    """The log-writer process: open a log from a spec on standard input, write every item
    handed over until ``close``, then wait for the next spec (a process that runs several
    logs' runs starts its writer once), until the end of the pipe (the loop's process is gone:
    what was handed over is kept); replies on standard output. SIGINT is ignored from the
    process's start (:mod:`telemetry.log_process`, before the imports)."""
    inp = sys.stdin.fileno()
    out = os.fdopen(os.dup(1), "wb")     # the replies get fd 1; stray prints go to stderr
    os.dup2(2, 1)
    from telemetry import mcap_sink      # noqa: F401  the SDK, imported before saying ready
    _reply(out, _READY)
    while True:                          # one log after another, until the pipe closes
        first = _receive(inp)
        if first is None:
            return 0
        try:
            log = InlineLog(first[0])
        except Exception as exc:       # noqa: BLE001  every failure goes back to the loop, in words
            _reply(out, "error", _words(exc, first[0].path))
            return 1
        _reply(out, "opened")
        code = _write_log(log, inp, out)
        del log
        if code is not None:
            return code
        gc.unfreeze()                    # the closed log's objects, cycles included, go now
        gc.collect()


def _write_log(log: InlineLog, inp: int, out) -> int | None:
    """Write every item handed over into ``log`` until ``close`` (None: the child may take
    another log) or a failure (the exit code); the end of the pipe (the loop's process is
    gone) keeps what was handed over and exits."""
    # what the writer builds is acyclic and freed by reference counting: the automatic
    # collector would only walk the rows being unpickled, slowing their unpickling. The
    # start-up heap is frozen (never walked) and a full collection runs between two windows
    # instead, when only the writer's own few objects are alive, in case something cyclic
    # does turn up
    gc.freeze()
    gc.disable()
    items = None
    try:
        while True:
            del items
            gc.collect()
            items = _receive(inp)
            if items is None:              # the loop's process is gone: keep what was handed over,
                log.abandon()              # without the summary section, as a crash leaves it
                os._exit(0)
            for item in items:
                tag = item[0]
                if type(tag) is not int:
                    log.row(item)
                elif tag == _COLUMNS:
                    log.columns(item[1])
                elif tag == _EVENT:
                    log.event(*item[1:])
                elif tag == _OUTCOME:
                    log.outcome(*item[1:])
                elif tag == _ESTIMATE:
                    log.estimate(*item[1:])
                elif tag == _SETTLE:
                    _reply(out, "settled")
                elif tag == _CLOSE:
                    info = log.close(item[1])
                    info["writer_peak_rss_mb"] = _peak_rss_mb()
                    _reply(out, "closed", info)
                    return None
    except Exception as exc:           # noqa: BLE001
        _reply(out, "error", _words(exc, log.path))
        return 1


def _peak_rss_mb() -> float | None:
    """This process's peak resident set, MB (ru_maxrss: KiB on Linux, bytes on macOS)."""
    try:
        import resource
    except ImportError:
        return None
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return round(peak / (1 << 20 if sys.platform == "darwin" else 1 << 10), 1)


def _words(exc: Exception, path) -> str:
    """What the loop's process is told of a failure in the writer (a bug also goes to stderr)."""
    if isinstance(exc, LogWriteError):
        return str(exc)
    import traceback

    traceback.print_exc()
    return f"MCAP log '{path}': the log-writer process failed ({type(exc).__name__}: {exc})"

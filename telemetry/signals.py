"""Deferring SIGINT and SIGTERM while a file or a pipe frame is being written.

An interrupt that lands inside a write cuts a record (a log's summary, a frame to the
log-writer process) and leaves the file unreadable past it. :func:`deferred` notes the signals
that arrive within it and raises the first one on leaving, when the write is whole:
``KeyboardInterrupt`` for SIGINT, :class:`telemetry.run_end.Interrupted` for SIGTERM. Blocks
nest: only the outermost one raises, once everything inside it is done. A second SIGINT while
one is held raises at once (the way out of a write that never ends).
"""

from __future__ import annotations

import contextlib
import signal
import threading

from telemetry.run_end import Interrupted

_noted: list[int] = []          # signals held by the outermost open block
_depth = 0                      # open blocks (the main thread's)


def _note(signum, frame) -> None:
    if signum == signal.SIGINT and signal.SIGINT in _noted:
        raise KeyboardInterrupt         # Ctrl-C twice: do not wait for the write
    _noted.append(signum)


@contextlib.contextmanager
def deferred():
    """Within: SIGINT and SIGTERM are noted, not raised; on leaving the outermost block, the
    first one noted is raised. Outside the main thread (where no Python signal handler runs):
    nothing."""
    global _depth
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    if _depth:                          # nested: the outer block holds and raises
        _depth += 1
        try:
            yield
        finally:
            _depth -= 1
        return
    _noted.clear()
    old = {s: signal.signal(s, _note) for s in (signal.SIGINT, signal.SIGTERM)}
    _depth = 1
    try:
        yield
    finally:
        _depth = 0
        for s, handler in old.items():
            signal.signal(s, handler)
        noted, _noted[:] = list(_noted), []
        if noted:
            if noted[0] == signal.SIGINT:
                raise KeyboardInterrupt
            raise Interrupted("SIGTERM")

"""Deferring SIGINT and SIGTERM while a file or a pipe frame is being written.

An interrupt that lands inside a write cuts a record (a log's summary, a frame to the
log-writer process) and leaves the file unreadable past it. :func:`deferred` notes the signals
that arrive within it and raises the first one on leaving, when the write is whole:
``KeyboardInterrupt`` for SIGINT, :class:`telemetry.run_end.Interrupted` for SIGTERM.
"""

from __future__ import annotations

import contextlib
import signal
import threading

from telemetry.run_end import Interrupted


@contextlib.contextmanager
def deferred():
    """Within: SIGINT and SIGTERM are noted, not raised; on leaving, the first one noted is
    raised. Outside the main thread (where no Python signal handler runs): nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    noted: list[int] = []
    note = lambda signum, frame: noted.append(signum)        # noqa: E731
    old = {s: signal.signal(s, note) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
        if noted:
            if noted[0] == signal.SIGINT:
                raise KeyboardInterrupt
            raise Interrupted("SIGTERM")

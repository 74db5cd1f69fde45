"""SIGINT and SIGTERM as exceptions, deferred while a file or a pipe frame is being written.

An interrupt that lands inside a write cuts a record (a log's summary, a frame to the
log-writer process) and leaves the file unreadable past it. :func:`deferred` notes the signals
that arrive within it and raises the first one on leaving, when the write is whole:
``KeyboardInterrupt`` for SIGINT, :class:`telemetry.run_end.Interrupted` for SIGTERM. Blocks
nest: only the outermost one raises, once everything inside it is done. A second SIGINT while
one is held raises at once (the way out of a write that never ends).

A program that owns its signals (the ``thetad`` command) calls :func:`install` once: its
handlers raise those exceptions and hold them inside a block, so a block costs a counter (the
loop opens one at every hand-over to the log writer). Without it, a block swaps the handlers in
and out, at a far higher cost.
"""

from __future__ import annotations

import signal
import threading

from telemetry.run_end import Interrupted

_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_noted: list[int] = []          # signals held by the open blocks
_depth = 0                      # open blocks (the main thread's)


def _raise(signum: int) -> None:
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Interrupted("SIGTERM")


def _handler(signum, frame) -> None:
    """Raise the signal's exception, or hold it while a block is open."""
    if not _depth:
        _raise(signum)
    if signum == signal.SIGINT and signal.SIGINT in _noted:
        raise KeyboardInterrupt         # Ctrl-C twice: do not wait for the write
    _noted.append(signum)


_installed = False              # whether install() made _handler the two signals' handler


def install() -> dict:
    """Make SIGINT and SIGTERM raise (held inside :func:`deferred` blocks) in the main thread;
    returns the handlers replaced, for :func:`restore` (nothing outside the main thread)."""
    global _installed
    if threading.current_thread() is not threading.main_thread():
        return {}
    previous = {s: signal.signal(s, _handler) for s in _owned()}
    _installed = True
    return previous


def _owned() -> tuple[int, ...]:
    """The signals to handle: those not ignored (a shell starting a job in the background, or
    nohup, ignores SIGINT for it; that stays so)."""
    return tuple(s for s in _SIGNALS if signal.getsignal(s) is not signal.SIG_IGN)


def restore(previous: dict) -> None:
    """Put back the handlers :func:`install` replaced."""
    global _installed
    for s, handler in previous.items():
        signal.signal(s, handler)
    if previous:                        # still ours when an outer install() put them there
        _installed = all(signal.getsignal(s) is _handler for s in _owned())


class deferred:
    """``with deferred():`` SIGINT and SIGTERM are noted, not raised; on leaving the outermost
    block, the first one noted is raised. Outside the main thread (where no Python signal
    handler runs): nothing."""

    __slots__ = ("_swapped", "_active")

    def __enter__(self) -> "deferred":
        global _depth
        self._active = threading.current_thread() is threading.main_thread()
        if not self._active:
            return self
        self._swapped = None
        if not _depth:
            _noted.clear()
            if not _installed:                   # nobody owns the signals: ours for the block
                self._swapped = {s: signal.signal(s, _handler) for s in _owned()}
        _depth += 1
        return self

    def __exit__(self, *exc) -> None:
        global _depth
        if not self._active:
            return
        _depth -= 1
        if not _depth:
            if self._swapped is not None:
                for s, handler in self._swapped.items():
                    signal.signal(s, handler)
            noted, _noted[:] = list(_noted), []
            if noted:
                _raise(noted[0])

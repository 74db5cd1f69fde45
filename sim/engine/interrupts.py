"""Interrupts (SIGINT, SIGTERM) in a run: raised as exceptions, deferred where a file is closing.

SIGINT arrives as :class:`KeyboardInterrupt`; :func:`raise_on_sigterm` makes SIGTERM arrive as
:class:`~telemetry.run_end.Interrupted`, so both unwind the same way: the loop stops, every
observer is told how the run ended (its log gets an ``interrupted`` end record) and closed.
:func:`telemetry.signals.deferred` holds both while a log or a product is being closed (and
while the log-writer process is handed a window), so that an interrupt never cuts a file inside
a record; the interrupt is raised as soon as the file is whole.
"""

from __future__ import annotations

import signal
import threading

from telemetry.run_end import Interrupted
from telemetry.signals import deferred

__all__ = ["deferred", "raise_on_sigterm"]


def _raise_sigterm(signum, frame) -> None:
    raise Interrupted("SIGTERM")


def raise_on_sigterm():
    """SIGTERM raises :class:`Interrupted` in the main thread from now on; returns the handler
    it replaced (None outside the main thread, where it does nothing)."""
    if threading.current_thread() is threading.main_thread():
        return signal.signal(signal.SIGTERM, _raise_sigterm)
    return None

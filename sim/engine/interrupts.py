"""Interrupts (SIGINT, SIGTERM) in a run: raised as exceptions, deferred where a file is closing.

SIGINT arrives as :class:`KeyboardInterrupt` and, once :func:`telemetry.signals.install` has run
(the ``thetad`` command does), SIGTERM as :class:`~telemetry.run_end.Interrupted`, so both
unwind the same way: the loop stops, every observer is told how the run ended (its log gets an
``interrupted`` end record) and closed. :func:`telemetry.signals.deferred` holds both while a
log or a product is being closed (and while the log-writer process is handed a window), so that
an interrupt never cuts a file inside a record; the interrupt is raised as soon as the file is
whole.
"""

from __future__ import annotations

from telemetry.signals import deferred, install, restore

__all__ = ["deferred", "install", "restore"]

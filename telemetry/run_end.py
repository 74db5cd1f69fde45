"""The end-of-run record: how a run ended, written as the log's last metadata record.

``run_end`` (MCAP metadata, every value a string):

==========  ===================================================================================
key         meaning
==========  ===================================================================================
status      ``completed`` (the run reached its end), ``interrupted`` (SIGINT or SIGTERM: the
            operator stopped it) or ``aborted`` (the run failed: a lost peer, a writer error, a
            non-finite truth …)
reason      why it ended early, one line (empty when completed)
cycles      cycles written to the log: every per-cycle channel holds cycles 0 … cycles − 1 of
            each of its vehicles
==========  ===================================================================================

A log without it was cut short (a crash, a kill, a full disk, an unfinished copy) or written by
a thetad from before the record existed (``run.log_format`` absent: read as such, see
``docs/replay.md``). Readers (``inspect``, ``verify``, ``replay``, ``plot``) call every log that
does not end with ``completed`` incomplete (exit 5), naming the status and the reason.
"""

from __future__ import annotations

from typing import Any

#: The metadata record's name.
RUN_END = "run_end"

#: ``run.log_format`` of logs that end with the record (absent: older logs).
LOG_FORMAT = "2"

STATUSES = ("completed", "interrupted", "aborted")


class Interrupted(Exception):
    """The operator stopped the run (SIGTERM; SIGINT arrives as KeyboardInterrupt)."""


def ending(status: str, reason: str = "") -> dict[str, Any]:
    """An end-of-run record (the writer adds the cycles it wrote)."""
    if status not in STATUSES:
        raise ValueError(f"end-of-run status {status!r}, expected one of {STATUSES}")
    return {"status": status, "reason": " ".join(str(reason).split())}


def ending_of(exc: BaseException) -> dict[str, Any]:
    """The end-of-run record of a run stopped by ``exc``."""
    if isinstance(exc, (KeyboardInterrupt, Interrupted)):
        return ending("interrupted", str(exc) or
                      ("SIGINT" if isinstance(exc, KeyboardInterrupt) else "SIGTERM"))
    text = str(exc).splitlines()[0] if str(exc) else ""
    return ending("aborted", f"{type(exc).__name__}: {text}" if text else type(exc).__name__)

"""What an interrupted command says: one line (what was interrupted, the cycle, where the
products are) and exit 130 (SIGINT) or 143 (SIGTERM), never a traceback.

A command notes what it is doing (:func:`doing`) and where its products go (:func:`products`);
the run's loop marks the cycle it stopped at on the exception (``stopped_at_cycle``, set by
:mod:`sim.engine.loop`). :func:`sim.app.main.main` prints :func:`one_line` for the interrupt.
"""

from __future__ import annotations

import signal
from dataclasses import dataclass, field
from pathlib import Path

EXIT_SIGINT = 128 + signal.SIGINT        # 130
EXIT_SIGTERM = 128 + signal.SIGTERM      # 143


@dataclass
class Activity:
    """What the command is doing now."""

    what: str = "start-up"
    products: list[str] = field(default_factory=list)
    #: products that a resume or a re-run finishes (a campaign's directory)
    resume: str = ""


ACTIVITY = Activity()


def doing(what: str) -> None:
    """Note what the command is doing now ("the design", "the loop", "case 12 of 200" …)."""
    ACTIVITY.what = what


def products(*paths: str | Path | None, resume: str = "") -> None:
    """Note where the command's products go (shown in the interrupt's line)."""
    ACTIVITY.products = [str(p) for p in paths if p is not None]
    ACTIVITY.resume = resume


def reset() -> None:
    ACTIVITY.what, ACTIVITY.products, ACTIVITY.resume = "start-up", [], ""


def one_line(exc: BaseException) -> tuple[str, int]:
    """The interrupt's line and exit code."""
    name = "SIGINT" if isinstance(exc, KeyboardInterrupt) else "SIGTERM"
    cycle = getattr(exc, "stopped_at_cycle", None)
    text = f"thetad: interrupted ({name}) during {ACTIVITY.what}"
    if cycle is not None:
        text += f" at cycle {cycle}" if ACTIVITY.what == "the loop" else f" (its loop at cycle {cycle})"
    if ACTIVITY.products and cycle is not None and ACTIVITY.what == "the loop":
        text += "; closed: " + ", ".join(
            p + (" (marked interrupted)" if p.endswith(".mcap") else "") for p in ACTIVITY.products)
    elif ACTIVITY.products:
        text += "; products in " + ", ".join(ACTIVITY.products)
    else:
        text += "; nothing was written"
    if ACTIVITY.resume:
        text += f"; {ACTIVITY.resume}"
    return text, EXIT_SIGINT if name == "SIGINT" else EXIT_SIGTERM


class LoopProgress:
    """The run's progress callback: notes, at the loop's first cycle, that the products named
    are being written (before it nothing was), then draws ``bar`` (a LazyProgress, or None)."""

    def __init__(self, bar, products_written: list) -> None:
        self.bar = bar
        self.products_written = products_written
        self.started = False

    def __call__(self, done: int, total: int) -> None:
        if not self.started:
            self.started = True
            doing("the loop")
            products(*self.products_written)
        if self.bar is not None:
            self.bar(done, total)


class StudyProgress:
    """A study's progress callback (``progress(done, total)`` after each case): notes the case
    under way, then draws ``bar`` (or None)."""

    def __init__(self, bar, noun: str = "case") -> None:
        self.bar, self.noun = bar, noun

    def __call__(self, done: int, total: int) -> None:
        doing(f"{self.noun} {min(done + 1, total)} of {total}" if done < total
              else "the products")
        if self.bar is not None:
            self.bar(done, total)

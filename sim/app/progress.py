"""A progress bar for long runs: it appears on stderr only once a run has taken 2 s.

The bar is redrawn from the caller's thread, at most every :data:`REDRAW_S` seconds, never by
a refresh thread of its own: a thread in the flight process would take the interpreter from the
control step in the middle of a cycle (the step's p99 and slips would show it)."""

from __future__ import annotations

import time

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

#: the shortest interval between two redraws, s
REDRAW_S = 0.25


class LazyProgress:
    """Callable ``progress(done, total)`` for :func:`sim.engine.run.run_scenario`.

    Parameters
    ----------
    label : str
        Shown before the bar.
    after_s : float
        Seconds of run time before the bar appears (short runs stay silent).
    """

    def __init__(self, label: str, after_s: float = 2.0) -> None:
        self.label = label
        self.after_s = after_s
        self._t0 = time.monotonic()
        self._progress: Progress | None = None
        self._task = None
        self._drawn = 0.0

    def __call__(self, done: int, total: int) -> None:
        now = time.monotonic()
        if self._progress is None:
            if now - self._t0 < self.after_s:
                return
            self._progress = Progress(TextColumn(self.label), BarColumn(), MofNCompleteColumn(),
                                      TimeRemainingColumn(), console=Console(stderr=True),
                                      transient=True, auto_refresh=False)
            self._progress.start()
            self._task = self._progress.add_task(self.label, total=total)
        redraw = done >= total or now - self._drawn >= REDRAW_S
        self._progress.update(self._task, completed=done, refresh=redraw)
        if redraw:
            self._drawn = now

    def close(self) -> None:
        """Remove the bar (if it was shown)."""
        if self._progress is not None:
            self._progress.stop()

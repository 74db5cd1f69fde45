"""The engine's cycles as log rows, built from the engine's thread after the flight step:
nothing here is inside the measured control step.

A row is a plain tuple in :class:`telemetry.cycle_rows.CycleRow`'s field order (what the logs
take, and what crosses the pipe to the log-writer process): building the named tuple itself
would add to every row a sizeable part of the log's cost in the loop.
"""

from __future__ import annotations

from sim.engine.loop import VehicleCycle
from telemetry.cycle_rows import controlled_row


def cycle_row(k: int, t_ns: int, c: VehicleCycle) -> tuple:
    """One vehicle's cycle as the engine saw it: truth, frame and (when controlled) the flight
    software's command, terms and timing, the input the truth integrated and the running cost."""
    frame = c.frame
    if c.command is None:
        return (c.name, k, t_ns, c.truth_state.tolist(), bool(frame.valid), frame.x.tolist(),
                frame.schedule, None, None, 0, 0, 0, "", [], [], 0, "", None, None)
    truth = c.truth
    return controlled_row(c.name, k, t_ns, c.truth_state.tolist(), frame, c.command,
                          c.u_applied.tolist(), c.record, truth.state_cost, truth.control_cost)


class ColumnWindow:
    """The log's cycles where the run keeps them in columns already: the truth's states and
    running costs, the frames (remade or kept) and the applied inputs in the loop's tracks
    (which keep the frames for it: :meth:`sim.engine.track.Track.keep_frames`), the flight
    software's records in each executive's cycle log. A cycle costs the window nothing but
    the count of its cycles (:attr:`added`); every ``every`` cycles :meth:`take` cuts the
    window out of the columns (bytes) for the log-writer process, which turns it back into
    the same rows (``telemetry.cycle_rows.rows_of_columns``).

    Parameters
    ----------
    records : mapping of vehicle → cycle log
        Each controlled vehicle's (:class:`fsw.executive.cycle_log.CycleLog`).
    every : int
        Cycles a window holds at most.
    cycles : int, optional
        The run's cycles when it runs them all (its end is known): its last ``every`` cycles go
        over in windows of ``every / TAIL_WINDOWS``, so that when the loop ends and waits for
        the writer (``settle``), the writer has a small window left to write, not a whole one.
    """

    #: the last window of a run of known length, cut in this many
    TAIL_WINDOWS = 5

    def __init__(self, records, every: int, cycles: int | None = None) -> None:
        self._records = records
        self.every = every
        self._tail_from = cycles - every if cycles is not None else None
        self._tail_every = max(1, -(-every // self.TAIL_WINDOWS))
        self._tracks = None
        self._k0 = 0                     # the window's first cycle
        #: the cycles handed to the observers so far: the window is cycles k0 … added − 1 (the
        #: observer sets it each cycle, and compares the cycle with :attr:`cut_at`: no call)
        self.added = 0
        #: the window's last cycle (it is cut at that cycle's end)
        self.cut_at = self._last_of(0)

    def _last_of(self, k0: int) -> int:
        """The last cycle of the window that starts at cycle ``k0``: ``every`` cycles, or in
        the run's last ``every`` cycles its fifths."""
        last = k0 + self.every - 1
        if self._tail_from is not None:
            last = min(last, max(self._tail_from, k0 + self._tail_every - 1))
        return last

    def start(self, tracks) -> None:
        """The loop's tracks (by vehicle, in the order of the cycles' rows), read from here
        on: each keeps its frames from the first cycle."""
        self._tracks = tracks
        for track in tracks.values():
            track.keep_frames()

    @property
    def ready(self) -> bool:
        """Whether the loop's tracks are known (:meth:`start`)."""
        return self._tracks is not None

    @property
    def pending(self) -> bool:
        return self.added > self._k0

    def take(self) -> dict:
        """The window of the cycles added since the last take (plain values and bytes)."""
        k0, k1 = self._k0, self.added
        vehicles = []
        for name, track in self._tracks.items():
            truth = track.truth_state[k0:k1]
            x, kinds, schedule = track.frames(k0, k1)
            v = {"name": name, "truth": (truth.tobytes(), truth.shape[1]),
                 "x": (x.tobytes(), x.shape[1]), "kinds": kinds, "schedule": schedule}
            if name in self._records:
                applied = track.u_applied[k0:k1]
                v["flight"] = {**self._records[name].window(k0, k1),
                               "u_applied": (applied.tobytes(), applied.shape[1]),
                               "costs": track.costs_after(k0, k1)}
            vehicles.append(v)
        t_ns = next(iter(self._tracks.values())).t_ns[k0:k1]
        self._k0 = k1
        self.cut_at = self._last_of(k1)
        return {"k0": k0, "t_ns": t_ns.tobytes(), "vehicles": vehicles}

"""Rerun output of a run: saved recordings (.rrd) and live streaming, one layout and blueprint.

A run is a table of rows, one per cycle (float64 columns); a :class:`Layout` says which column
goes to which entity. Timelines: ``cycle`` (sequence = the cycle number) and ``sim_time`` (exact
integer-ns durations). Data are sent as columns (``send_columns``): no wall-clock timeline is
added. Entity paths: ``state/<name>``, ``command/<name>``, ``model/<name>``, ``timing/step_us``;
2-D trajectories ``plots/<name>`` (e.g. the RLV's altitude over downrange) and 3-D orbits
``orbits/<body>/now`` (the moving point) and, in saved files, ``orbits/<body>/path``.

Live streaming (:class:`LiveStream`) never stalls the caller: rows go into a bounded queue that a
background thread sends in batches; a row the queue cannot take is dropped and counted, and a
decimation factor keeps only every N-th cycle.
"""

from __future__ import annotations

import os
import queue
import threading
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Layout:
    """Which row column feeds which entity.

    Attributes
    ----------
    series : group → name → column
    plots_2d : name → (x column, y column)
    bodies : body → column of its x position (y, z follow)
    views : (title, entity paths) of each time-series view (default: one per group)
    """

    series: dict[str, dict[str, int]]
    plots_2d: dict[str, tuple[int, int]] = field(default_factory=dict)
    bodies: dict[str, int] = field(default_factory=dict)
    views: tuple[tuple[str, tuple[str, ...]], ...] = ()
    #: columns of the relative position ρ and of its reference ρ_d (3 each), or None
    relative: tuple[int, int] | None = None
    #: column of the downrange X (ft) that is a timeline of its own (``downrange_ft``), or None
    downrange: int | None = None
    #: state name → ((low, high), X where the band applies): the goal drawn beside the state
    bands: dict[str, tuple[tuple[float, float], float]] = field(default_factory=dict)
    #: radius of the central body drawn to scale in the orbits' view (the Earth, km), or None
    central_radius: float | None = None


#: entity path of the run's events (guard truncations, budget slips, mode changes, faults)
EVENTS = "events"
#: colors of the orbit paths that must be told apart (RGB)
BODY_COLORS = {"chief": [255, 170, 60], "deputy": [80, 210, 255]}
#: the blueprint's tabs: entity group -> the tab its views are in (the vehicle's signals
#: first, with its trajectory; then the law's terms; then the flight software's timing)
TABS = {"state": "vehicle", "command": "vehicle", "model": "vehicle", "error": "vehicle",
        "docking": "vehicle", "plots": "vehicle", "terms_norm": "θ-D terms",
        "terms_share": "θ-D terms", "estimate_error": "estimator", "estimate_bound": "estimator",
        "innovation": "estimator", "nees": "estimator", "timing": "flight software"}
#: the downrange timeline of a run scheduled on X (ft)
DOWNRANGE = "downrange_ft"
#: how far before the point where a goal applies its band is drawn (the goal's unit: ft)
BAND_LEAD = 2000.0


def blueprint(layout: Layout):
    """The default blueprint: tabs by kind of signal (:data:`TABS`: the vehicle's states and
    commands beside its 2-D and 3-D views, the θ-D terms, the estimator, the flight software's
    timing), in
    each one time series per physical group, titled with its unit and showing the whole run
    (the current cycle is the time cursor); the run's events as a log under the tabs."""
    import rerun.blueprint as rrb

    timelines = ("sim_time", "cycle") + ((DOWNRANGE,) if layout.downrange is not None else ())
    whole_run = [rrb.VisibleTimeRange(timeline, start=rrb.TimeRangeBoundary.infinite(),
                                      end=rrb.TimeRangeBoundary.infinite())
                 for timeline in timelines]
    views = layout.views or tuple((group, (f"/{group}/**",)) for group in layout.series)
    # the x axis spans the whole run too (its default view follows a window around the cursor)
    whole_axis = rrb.TimeAxis(view_range=rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(),
                                                       end=rrb.TimeRangeBoundary.infinite()))
    tabs: dict[str, list] = {}          # one tab a kind of signal, in the order of TABS
    for title, paths in views:
        tab = TABS.get(paths[0].strip("/").split("/")[0], "vehicle")
        tabs.setdefault(tab, []).append(rrb.TimeSeriesView(
            origin="/", contents=list(paths), name=title, time_ranges=whole_run,
            axis_x=whole_axis))
    extra = []
    if layout.plots_2d:
        extra.append(rrb.Spatial2DView(origin="/plots", name="trajectory"))
    if layout.relative is not None:
        extra.append(rrb.Spatial3DView(origin="/lvlh",
                                       name="deputy in the chief's LVLH frame, reference PCO"))
    if layout.bodies:
        formation = any(b not in ("chief", "deputy") for b in layout.bodies)
        extra.append(rrb.Spatial3DView(origin="/orbits", name=(
            "the formation converging on the leader (3-D)" if formation else "ECI orbits")))
    order = [t for t in dict.fromkeys(TABS.values()) if t in tabs]
    pages = [rrb.Grid(*tabs[t], name=t) for t in order]
    if extra:                           # the trajectory beside the vehicle's signals
        first = rrb.Horizontal(pages[0], *extra, name=order[0]) if pages else None
        pages = [first, *pages[1:]] if first is not None else list(extra)
    main = rrb.Tabs(*pages, active_tab=0) if len(pages) > 1 else pages[0]
    events = rrb.TextLogView(origin=f"/{EVENTS}", name="events (guard, budget, modes, faults)")
    parts = [rrb.Vertical(main, events, row_shares=[5, 1])]
    if layout.downrange is not None:          # open over downrange, as the seed's figures are
        parts.append(rrb.TimePanel(timeline=DOWNRANGE, state="collapsed"))
    return rrb.Blueprint(*parts, collapse_panels=True)


def send_bands(rec, layout: Layout) -> None:
    """The goal's bands (``layout.bands``) as two-point series on the downrange timeline, over
    the last :data:`BAND_LEAD` before the point where they apply."""
    import rerun as rr

    for name, ((low, high), at) in layout.bands.items():
        where = np.array([at - BAND_LEAD, at])
        index = [rr.TimeColumn(DOWNRANGE, sequence=np.round(where).astype(np.int64))]
        for side, value in (("low", low), ("high", high)):
            rec.send_columns(f"goal/{name}/{side}", indexes=index,
                             columns=rr.Scalars.columns(scalars=np.full(2, float(value))))


def _downrange_of(layout: Layout, cycles, rows) -> dict[int, int] | None:
    """cycle → downrange (ft) of a run with a downrange timeline, for placing its events."""
    if layout.downrange is None:
        return None
    xs = np.round(np.asarray(rows, dtype=float)[:, layout.downrange]).astype(np.int64)
    return {int(k): int(x) for k, x in zip(cycles, xs)}


def send_events(rec, events, downrange: dict[int, int] | None = None) -> None:
    """Log ``events`` — (cycle, sim time ns, level, text) — as text entries on the timelines
    (on the downrange one too, when given: cycle → ft)."""
    import rerun as rr

    events = list(events)
    if not events:
        return
    indexes = [rr.TimeColumn("cycle", sequence=np.array([e[0] for e in events], dtype=np.int64)),
               rr.TimeColumn("sim_time", duration=np.array([e[1] for e in events], dtype=np.int64)
                             .astype("timedelta64[ns]"))]
    if downrange:
        first = min(downrange.values())
        indexes.append(rr.TimeColumn(DOWNRANGE, sequence=np.array(
            [downrange.get(e[0], first) for e in events], dtype=np.int64)))
    rec.send_columns(EVENTS, indexes=indexes,
                     columns=rr.TextLog.columns(text=[e[3] for e in events],
                                                level=[e[2] for e in events]))


def _recording(application_id: str, recording_id: str | None, name: str | None = None):
    import rerun as rr

    rec = rr.RecordingStream(application_id, recording_id=recording_id, send_properties=False)
    if name:
        rec.send_recording_name(name)
    return rec


def upright(rows: np.ndarray, cx: int, cy: int) -> np.ndarray:
    """(x, −y) of two columns: Rerun's 2-D space points y down, so a plot's y (the RLV's
    altitude) is drawn negated to read upright (a descent as a descent)."""
    return np.column_stack([rows[:, cx], -rows[:, cy]])


def send_rows(rec, layout: Layout, cycles: np.ndarray, sim_time_ns: np.ndarray,
              rows: np.ndarray) -> None:
    """Send ``rows`` (K, C) at ``cycles``/``sim_time_ns`` (K,) to ``rec``, one call per entity."""
    import rerun as rr

    rows = np.asarray(rows, dtype=float)
    indexes = [rr.TimeColumn("cycle", sequence=np.asarray(cycles, dtype=np.int64)),
               rr.TimeColumn("sim_time", duration=np.asarray(sim_time_ns, dtype=np.int64)
                             .astype("timedelta64[ns]"))]
    if layout.downrange is not None:          # X (ft, to the foot) as a timeline of its own
        indexes.append(rr.TimeColumn(DOWNRANGE, sequence=np.round(rows[:, layout.downrange])
                                     .astype(np.int64)))
    for group, named in layout.series.items():
        for name, col in named.items():
            rec.send_columns(f"{group}/{name}", indexes=indexes,
                             columns=rr.Scalars.columns(scalars=rows[:, col]))
    ones = [1] * len(rows)
    for name, (cx, cy) in layout.plots_2d.items():
        rec.send_columns(f"plots/{name}", indexes=indexes,
                         columns=rr.Points2D.columns(positions=upright(rows, cx, cy))
                         .partition(ones))
    for body, c in layout.bodies.items():
        rec.send_columns(f"orbits/{body}/now", indexes=indexes,
                         columns=rr.Points3D.columns(positions=rows[:, c:c + 3]).partition(ones))
    if layout.relative is not None:
        rel, ref = layout.relative
        rec.send_columns("lvlh/deputy/now", indexes=indexes,
                         columns=rr.Points3D.columns(positions=rows[:, rel:rel + 3]).partition(ones))
        rec.send_columns("lvlh/reference/now", indexes=indexes,
                         columns=rr.Points3D.columns(positions=rows[:, ref:ref + 3]).partition(ones))


#: rows a saved recording holds at most; a longer run keeps every N-th cycle (the events and
#: the first and last cycles are always kept; the MCAP log keeps every cycle)
MAX_ROWS = 20_000


def decimation(n_rows: int, max_rows: int = MAX_ROWS) -> int:
    """The N of "every N-th cycle" that keeps a recording of ``n_rows`` within ``max_rows``."""
    return max(1, -(-int(n_rows) // int(max_rows)))


def write_rrd(path: str | os.PathLike[str], layout: Layout, cycles: np.ndarray,
              sim_time_ns: np.ndarray, rows: np.ndarray, application_id: str = "thetad",
              recording_id: str | None = None, events=(), name: str | None = None,
              max_rows: int = MAX_ROWS) -> int:
    """Write a run to an .rrd file with the default blueprint (plus the static full paths and
    the run's ``events``, :func:`send_events`); a run longer than ``max_rows`` cycles keeps
    every N-th (and the last), which an event at the first cycle says. Returns N."""
    import rerun as rr

    rec = _recording(application_id, recording_id)
    rec.save(str(path), default_blueprint=blueprint(layout))
    if name:
        rec.send_recording_name(name)
    rows = np.asarray(rows, dtype=float)
    cycles, sim_time_ns = np.asarray(cycles), np.asarray(sim_time_ns)
    every = decimation(len(rows), max_rows)
    events = list(events)
    if every > 1:
        keep = np.zeros(len(rows), dtype=bool)
        keep[::every] = True
        keep[-1] = True
        events.insert(0, (int(cycles[0]), int(sim_time_ns[0]), "INFO",
                          f"decimated: 1 cycle in {every} of {len(rows)} shown (the MCAP "
                          f"log has them all)"))
        downrange = _downrange_of(layout, cycles, rows)
        cycles, sim_time_ns, rows = cycles[keep], sim_time_ns[keep], rows[keep]
    else:
        downrange = _downrange_of(layout, cycles, rows)
    send_rows(rec, layout, cycles, sim_time_ns, rows)
    send_events(rec, events, downrange)
    send_bands(rec, layout)
    for name, (cx, cy) in layout.plots_2d.items():
        rec.log(f"plots/{name}/path", rr.LineStrips2D([upright(rows, cx, cy)]), static=True)
    for body, c in layout.bodies.items():
        color = BODY_COLORS.get(body)
        rec.log(f"orbits/{body}/path", rr.LineStrips3D([rows[:, c:c + 3]], labels=[body],
                                                       colors=None if color is None else [color]),
                static=True)
    if layout.central_radius is not None:
        rec.log("orbits/earth", rr.Ellipsoids3D(radii=[layout.central_radius], labels=["Earth"],
                                                colors=[[60, 110, 200]]), static=True)
    if layout.relative is not None:
        rel, ref = layout.relative
        rec.log("lvlh/deputy/path", rr.LineStrips3D([rows[:, rel:rel + 3]]), static=True)
        rec.log("lvlh/reference/path", rr.LineStrips3D([rows[:, ref:ref + 3]],
                                                       colors=[[128, 128, 128]]), static=True)
        rec.log("lvlh/chief", rr.Points3D([[0.0, 0.0, 0.0]], radii=[0.5], labels=["chief"]),
                static=True)
    rec.flush()
    rec.disconnect()
    return every


class _Event(tuple):
    """An event in the live stream's queue: (cycle, sim time ns, level, text)."""

    def __new__(cls, cycle: int, t_ns: int, level: str, text: str) -> "_Event":
        return super().__new__(cls, (cycle, t_ns, level, text))


class LiveStream:
    """Stream rows to a running Rerun viewer (gRPC ``url``) from a background thread.

    Parameters
    ----------
    url : str
        e.g. ``rerun+http://127.0.0.1:9876/proxy``.
    layout : Layout
    every : int
        Keep every ``every``-th cycle (decimation, ≥ 1).
    capacity : int
        Rows the queue holds; beyond it, rows are dropped and counted.
    """

    _STOP = None

    def __init__(self, url: str, layout: Layout, every: int = 1, capacity: int = 4096,
                 application_id: str = "thetad", recording_id: str | None = None,
                 name: str | None = None) -> None:
        if every < 1:
            raise ValueError(f"rerun decimation {every}: expected an integer >= 1")
        self.url = url
        self.layout = layout
        self.every = int(every)
        self.offered = self.sent = self.dropped = self.decimated = 0
        self.events_sent = self.dropped_events = 0
        #: cycle → downrange (ft) of the rows sent, for the events on that timeline
        self._downrange: dict[int, int] = {}
        self.error: str | None = None
        self._queue: queue.Queue = queue.Queue(maxsize=capacity)
        self._rec = _recording(application_id, recording_id)
        self._name = name
        self._connected = False
        self._thread = threading.Thread(target=self._run, name="rerun-live", daemon=True)
        self._thread.start()

    def event(self, cycle: int, t_ns: int, level: str, text: str) -> None:
        """Hand one event — (cycle, sim time ns, level, text), as :func:`send_events` takes
        them — to the sender, for the events log; never blocks (dropped and counted when the
        queue is full)."""
        try:
            self._queue.put_nowait(_Event(int(cycle), int(t_ns), level, text))
        except queue.Full:
            self.dropped_events += 1

    def offer(self, cycle: int, t_ns: int, row: np.ndarray) -> None:
        """Hand one cycle's row to the sender; never blocks."""
        self.offered += 1
        if cycle % self.every:
            self.decimated += 1
            return
        try:
            self._queue.put_nowait((cycle, t_ns, row))
        except queue.Full:
            self.dropped += 1

    def _reachable(self) -> bool:
        """Whether something accepts TCP connections at the URL's host and port (checked once,
        in this thread, so that an absent viewer costs drops instead of the SDK's retries)."""
        import socket
        from urllib.parse import urlsplit

        try:
            parts = urlsplit(self.url.removeprefix("rerun+"))
            with socket.create_connection((parts.hostname, parts.port or 9876), timeout=1.0):
                return True
        except (OSError, ValueError) as exc:
            self.error = f"viewer at {self.url} unreachable: {exc}"
            return False

    def _run(self) -> None:
        if self._reachable():
            try:
                self._rec.connect_grpc(self.url, default_blueprint=blueprint(self.layout))
                if self._name:
                    self._rec.send_recording_name(self._name)
                send_bands(self._rec, self.layout)
                self._connected = True
            except Exception as exc:             # a bad URL: keep draining, count as dropped
                self.error = f"{type(exc).__name__}: {exc}"
        while True:
            batch = [self._queue.get()]
            while len(batch) < 1024:
                try:
                    batch.append(self._queue.get(timeout=0.02))
                except queue.Empty:
                    break
            stop = batch[-1] is self._STOP
            self._send_rows([b for b in batch if b is not self._STOP
                             and not isinstance(b, _Event)])
            self._send_events([b for b in batch if isinstance(b, _Event)])  # (after: downrange)
            if stop:
                return

    def _send_events(self, events: list) -> None:
        """The batch's events to the viewer (none sent after an error, or unconnected)."""
        if not events or self.error is not None or not self._connected:
            return
        try:
            send_events(self._rec, events, self._downrange or None)
            self.events_sent += len(events)
        except Exception as exc:
            self.error = f"{type(exc).__name__}: {exc}"

    def _send_rows(self, rows: list) -> None:
        """The batch's rows to the viewer; after an error they are dropped and counted."""
        if not rows:
            return
        if self.error is not None:
            self.dropped += len(rows)
            return
        try:
            cycles, table = np.array([r[0] for r in rows]), np.array([r[2] for r in rows])
            send_rows(self._rec, self.layout, cycles, np.array([r[1] for r in rows]), table)
            self.sent += len(rows)
            if self.layout.downrange is not None:
                self._downrange.update(_downrange_of(self.layout, cycles, table))
        except Exception as exc:
            self.error = f"{type(exc).__name__}: {exc}"
            self.dropped += len(rows)

    def close(self, timeout_s: float = 5.0) -> dict:
        """Send what is queued (waiting at most ``timeout_s``), disconnect; return the counters."""
        try:
            self._queue.put(self._STOP, timeout=timeout_s)
        except queue.Full:
            pass
        self._thread.join(timeout=timeout_s)
        if self._connected:
            try:
                self._rec.flush(timeout_sec=timeout_s)
                self._rec.disconnect()
            except Exception as exc:             # a viewer gone mid-run: reported, not raised
                self.error = self.error or f"{type(exc).__name__}: {exc}"
        return self.stats()

    def stats(self) -> dict:
        """``offered``, ``sent`` (handed to the Rerun SDK), ``dropped``, ``decimated`` rows,
        ``every``, ``events`` sent and ``events_dropped``, ``error`` (None when the viewer took
        everything)."""
        return {"url": self.url, "every": self.every, "offered": self.offered, "sent": self.sent,
                "dropped": self.dropped, "decimated": self.decimated,
                "events": self.events_sent, "events_dropped": self.dropped_events,
                "error": self.error}

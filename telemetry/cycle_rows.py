"""One vehicle's cycle as a row of plain values, and the telemetry messages a row becomes.

The engine hands the log one :class:`CycleRow` per vehicle and cycle: numbers, lists and strings,
cheap to build, to pickle and to send to the log-writer process (:mod:`telemetry.log_writer`).
:class:`CycleMessages` turns rows into thetad's messages (and, for orbits, the standard Foxglove
``/tf`` and ``/poses``) on an :class:`~telemetry.mcap_sink.McapSink`. The in-process log and the
log-writer process use these same two classes, so both write the same bytes.
"""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING, Any, Callable, NamedTuple, Sequence

from telemetry import messages as msg

_TRUTH, _SENSOR, _COMMAND = msg.TRUTH_STATE.topic, msg.SENSOR_FRAME.topic, msg.COMMAND.topic
_TERMS, _TIMING, _COST = msg.THETAD_TERMS.topic, msg.TIMING.topic, msg.COST.topic

if TYPE_CHECKING:
    from telemetry.mcap_sink import McapSink


class VehicleNames(NamedTuple):
    """What names one vehicle's numbers in its messages."""

    #: the vehicle's name in multi-vehicle runs (every message's ``vehicle``), else None
    vehicle: str | None
    #: the truth state's entries (empty where the truth is not logged: the HIL flight process)
    truth_names: tuple[str, ...]
    #: the measured vector's entries (the sensor frame)
    measurement_names: tuple[str, ...]
    #: the command's entries
    control_names: tuple[str, ...]
    #: the truth state's frame (``eci`` for orbits)
    truth_frame: str
    #: the flight software's per-cycle budget, ns (0: none)
    budget_ns: int
    #: the estimate's entries (empty: the measured vector's)
    estimate_names: tuple[str, ...] = ()


class CycleRow(NamedTuple):
    """One vehicle's cycle ``k`` at simulation time ``t_ns`` (ns).

    ``truth`` None: no truth in this process (the HIL flight process); ``u`` None: the vehicle is
    not controlled (no command, terms or timing); ``state_cost`` None: no cost message. Units
    are the run's (``run.units`` metadata).
    """

    vehicle: str | None
    k: int
    t_ns: int
    truth: list[float] | None
    valid: bool
    x: list[float]
    schedule: float | None
    u: list[float] | None
    u_applied: list[float] | None
    gain_cycle: int
    terms_used: int
    terms_planned: int
    guard: str
    contributions: list[list[float]]
    term_norms: list[float]
    step_ns: int
    event: str
    state_cost: float | None
    control_cost: float | None


class CycleMessages:
    """Writes one vehicle's rows, events and outcome as messages on ``sink``."""

    def __init__(self, sink: "McapSink", names: VehicleNames) -> None:
        self.sink = sink
        self._names = names
        # orbit scenarios: every body's ECI position as standard Foxglove messages (/tf, /poses)
        self._bodies = {name[:-3]: i for i, name in enumerate(names.truth_names)
                        if name.endswith("_rx")}
        if self._bodies:
            sink.register_bodies(tuple(self._bodies))
        #: the row → messages function of this vehicle's (:func:`message_builder`)
        self._messages = message_builder(names)
        #: whether the names (the named fields' keys) are all plain strings: a row's messages
        #: are encoded by the finite path only then (orjson takes keys of exactly ``str`` there,
        #: not numpy's strings or a ``StrEnum``)
        self._string_keys = all(type(name) is str for name in (
            *names.truth_names, *names.measurement_names, *names.control_names))

    def row(self, r: CycleRow | tuple, finite: bool | None = None) -> None:
        """The row's messages, in this order: truth state, sensor frame, command, terms, timing,
        cost, poses (each when the row has it; poses for controlled vehicles). ``r`` may be a
        plain tuple in :class:`CycleRow`'s order (as rows cross the pipe: cheaper to pickle).
        ``finite``: whether every number of the row is known to be finite (True: the caller
        checked its whole window, :func:`window_finite`); None: checked here."""
        (_, k, t_ns, truth, _, x, schedule, u, u_applied, _, _, _, _, contributions, term_norms,
         _, _, state_cost, control_cost) = r
        if finite is None:
            finite = _all_finite(truth, x, schedule, u, u_applied, contributions, term_norms,
                                 state_cost, control_cost)
        self.sink.write_cycle(k, t_ns, self._messages(r), self._string_keys and finite)
        if self._bodies and truth is not None and u is not None:
            self.sink.publish_bodies(t_ns, {body: truth[i:i + 3]
                                            for body, i in self._bodies.items()})

    def event(self, k: int, t_ns: int, kind: str, detail: str) -> None:
        """One event of this vehicle's (slip, degradation, mode change, link drop)."""
        self.sink.publish(msg.EVENT, k, t_ns, {"kind": kind, "detail": detail},
                          self._names.vehicle)

    def estimate(self, k: int, t_ns: int, x: list, P: list, innovation: list,
                 updated: bool) -> None:
        """The estimator's estimate of cycle ``k`` (x̂, its covariance P as rows, the frame's
        innovation; :mod:`fsw.estimation`'s, as plain lists)."""
        names = self._names
        sigma = [float(P[i][i]) ** 0.5 if P[i][i] >= 0 else float("nan")
                 for i in range(len(x))]
        state_names = names.estimate_names or names.measurement_names[:len(x)]
        self.sink.publish(msg.ESTIMATE, k, t_ns, {
            "x": dict(zip(state_names, x)), "sigma": dict(zip(state_names, sigma)), "P": P,
            "innovation": dict(zip(names.measurement_names, innovation)),
            "updated": bool(updated)}, names.vehicle)

    def outcome(self, k: int, t_ns: int, summary: dict) -> None:
        """The run's summary and outcomes for this vehicle (once, at the end)."""
        self.sink.publish(msg.OUTCOME, k, t_ns, {"summary": summary}, self._names.vehicle)


def controlled_row(vehicle, k: int, t_ns: int, truth: list | None, frame, command,
                   u_applied: list | None, record, state_cost: float | None,
                   control_cost: float | None) -> tuple:
    """The :class:`CycleRow` (as a plain tuple) of a commanded vehicle: its frame
    (``x``, ``valid``, ``schedule``, ``t_ns``), the flight software's command (``u``) and the
    terms and timing of its cycle record (``record.step``: ``terms_used``, ``guard``,
    ``contributions``, ``term_norms``; ``gain_cycle``, ``terms_planned``, ``step_ns``,
    ``event``), with what the caller knows of the truth (duck-typed: nothing of the flight
    software is imported here)."""
    step = record.step
    return (vehicle, k, t_ns, truth, bool(frame.valid), frame.x.tolist(), frame.schedule,
            command.u.tolist(), u_applied, record.gain_cycle, step.terms_used,
            record.terms_planned, step.guard, step.contributions.tolist(),
            step.term_norms.tolist(), record.step_ns, record.event, state_cost, control_cost)


def flight_row(frame, command, record, vehicle=None) -> tuple:
    """What a flight process alone (``hil-fsw``) saw and did for ``vehicle``: the frame,
    command, terms and timing (no truth, no applied input, no cost)."""
    return controlled_row(vehicle, record.cycle, frame.t_ns, None, frame, command, None,
                          record, None, None)


def observed_row(vehicle, k: int, frame) -> tuple:
    """What a flight process received for a vehicle it observes and does not command (a
    formation's leader): its frame of cycle ``k`` alone."""
    return (vehicle, k, frame.t_ns, None, bool(frame.valid), frame.x.tolist(), frame.schedule,
            None, None, 0, 0, 0, "", [], [], 0, "", None, None)


def _all_finite(truth, x, schedule, u, u_applied, contributions, norms, state_cost,
                control_cost) -> bool:
    """Whether every number of a row's messages is finite (then they are encoded without
    looking for the ``null`` a non-finite float becomes): a sum is finite only when each of
    its terms is (a NaN or an infinity makes it NaN or infinite), so one sum per field
    decides; a sum that overflows says no, and its messages take the full check (the same
    bytes, :func:`telemetry.jsonsafe.encode_message`). The keys are the caller's to check
    (:class:`CycleMessages` takes this path only for names of exactly ``str``)."""
    total = sum(x) + sum(norms)
    for values in (truth, u, u_applied):
        if values is not None:
            total += sum(values)
    for share in contributions:
        total += sum(share)
    for value in (schedule, state_cost, control_cost):
        if value is not None:
            total += value
    return math.isfinite(total)


def named_fields(names: Sequence[str]) -> Callable[[Sequence[float]], dict[str, float]]:
    """The function ``values → {names[0]: values[0], names[1]: values[1], …}`` that makes a
    message's named fields (``state``, ``x``, ``u``) from a vector with one value per name.

    It is made once per vehicle from its names, as :func:`collections.namedtuple` makes its
    classes (the names are the function's globals, so no text of theirs is code): faster than
    ``dict(zip(names, values))`` on these short vectors, of which the log writer makes four
    or more every cycle. A vector shorter than the names raises IndexError."""
    keys = {f"_k{i}": name for i, name in enumerate(names)}     # the names as given, unread
    body = ", ".join(f"{key}: v[{i}]" for i, key in enumerate(keys))
    return eval(f"lambda v: {{{body}}}", keys)      # noqa: S307  (no text from the names)


#: the text of a vehicle's row → messages function (:func:`message_builder`): HEAD stands for
#: every message's head, which the builder spells out; the other capitals are its globals
_MESSAGES_OF_ROW = """
def messages(r):
    (_, k, t_ns, truth, valid, x, schedule, u, u_applied, gain_cycle, terms_used,
     terms_planned, guard, contributions, term_norms, step_ns, event, state_cost,
     control_cost) = r
    out = []
    if truth is not None:
        out.append((TRUTH, {HEAD, "frame": FRAME, "state": STATE(truth)}))
    sensed = {HEAD, "valid": valid, "x": MEASURED(x)}
    if schedule is not None:          # absent for time-scheduled plants
        sensed["schedule"] = schedule
    out.append((SENSOR, sensed))
    if u is not None:
        if u_applied is None:
            out.append((COMMAND, {HEAD, "u": CONTROL(u)}))
        else:
            out.append((COMMAND, {HEAD, "u": CONTROL(u), "u_applied": CONTROL(u_applied)}))
        out.append((TERMS, {HEAD, "gain_cycle": gain_cycle, "terms_used": terms_used,
                            "terms_planned": terms_planned, "guard": guard,
                            "contributions": contributions, "term_norms": term_norms}))
        out.append((TIMING, {HEAD, "step_ns": step_ns, "budget_ns": BUDGET_NS,
                             "event": event}))
    if state_cost is not None:
        out.append((COST, {HEAD, "state": state_cost, "control": control_cost}))
    return out
"""


def message_builder(names: VehicleNames) -> Callable[[CycleRow | tuple], list]:
    """The function ``row → [(topic, message), …]`` of one vehicle's: the messages of
    :meth:`CycleMessages.row`, each its head (``cycle``, ``t_ns`` and, in multi-vehicle runs,
    ``vehicle``: :meth:`~telemetry.mcap_sink.McapSink.publish`'s order), then its payload.

    Made once per vehicle from one fixed text (:data:`_MESSAGES_OF_ROW`), as
    :func:`named_fields` is: the head is spelled out in each message's dict display rather
    than merged into it from a head dict, which would cost a merge for every message; the
    vehicle's name, frame and budget are the function's globals (no text of theirs
    is code)."""
    head = '"cycle": k, "t_ns": t_ns'
    if names.vehicle is not None:
        head += ', "vehicle": VEHICLE'
    scope = {"TRUTH": _TRUTH, "SENSOR": _SENSOR, "COMMAND": _COMMAND, "TERMS": _TERMS,
             "TIMING": _TIMING, "COST": _COST, "VEHICLE": names.vehicle,
             "FRAME": names.truth_frame, "BUDGET_NS": names.budget_ns,
             "STATE": named_fields(names.truth_names),
             "MEASURED": named_fields(names.measurement_names),
             "CONTROL": named_fields(names.control_names)}
    code = compile(_MESSAGES_OF_ROW.replace("HEAD", head), "<cycle_rows.message_builder>",
                   "exec")
    exec(code, scope)                                       # noqa: S102  (our text only)
    return scope["messages"]


def rows_of_columns(window: dict[str, Any]) -> list[tuple]:
    """The rows (plain tuples in :class:`CycleRow`'s order) of a column window: what the loop
    hands the log-writer process instead of one row a cycle when it keeps the cycles in columns
    already (``sim/engine/log_rows.py``, :class:`ColumnWindow`). Cycle by cycle, vehicle by
    vehicle, as the rows were made: the same values (float64 bytes read back as Python floats,
    as ``tolist`` gives them), so the same messages.

    ``window``: ``k0`` (the first cycle), ``t_ns`` (int64 bytes, one per cycle) and
    ``vehicles`` (in row order), each with ``name``, ``truth`` and ``x`` ((float64 bytes,
    values a row)), ``kinds`` (a byte a cycle: :data:`FRAME_VALID`, :data:`FRAME_SCHEDULED`),
    ``schedule`` (float64 bytes, one per cycle) and, for a controlled vehicle, ``flight``: its
    cycle log's window (``ints`` and ``floats`` bytes in the log's layout: ``scalars``,
    ``vectors``, ``texts``), ``u_applied`` and ``costs`` (float64 bytes: each cycle's state
    and control cost in turn)."""
    from array import array

    k0, t_ns = window["k0"], array("q", window["t_ns"]).tolist()
    n = len(t_ns)
    cycles = range(k0, k0 + n)
    columns = []                    # per vehicle: the row's fields after (vehicle, k, t), by cycle
    for v in window["vehicles"]:
        name, truth, x = v["name"], _rows(*v["truth"]), _rows(*v["x"])
        kinds = v["kinds"]
        valid = list(map(_VALID_OF_KIND.__getitem__, kinds))
        schedule = array("d", v["schedule"]).tolist()
        if any(not kind & FRAME_SCHEDULED for kind in kinds):   # frames without a value
            schedule = [value if kind & FRAME_SCHEDULED else None
                        for kind, value in zip(kinds, schedule)]
        f = v.get("flight")
        if f is None:               # not controlled: no command, terms, timing or cost
            shares, norms = ([[] for _ in range(n)] for _ in range(2))    # each row's own
            columns.append(zip([name] * n, cycles, t_ns, truth, valid, x, schedule,
                               [None] * n, [None] * n, [0] * n, [0] * n, [0] * n, [""] * n,
                               shares, norms, [0] * n, [""] * n, [None] * n, [None] * n,
                               strict=True))
            continue
        # the cycle log's window, read column by column: its integers (texts by their tables),
        # then its float vectors (u, the terms' shares, their norms), each cycle's in layout order
        names, ints = f["scalars"], array("q", f["ints"]).tolist()
        width = len(names)
        scalar = {field: ints[j::width] for j, field in enumerate(names)}
        for field, table in f["texts"].items():
            scalar[field] = [table[code] for code in scalar[field]]
        floats = array("d", f["floats"]).tolist()
        shapes = [shape for _, shape in f["vectors"]]
        stride = sum(_size(shape) for shape in shapes)
        vectors, at = [], 0
        for shape in shapes:
            if len(shape) == 2:     # each cycle's rows of the matrix, then grouped by cycle
                parts = _cut(floats, _slices(n * shape[0], shape[1], stride, at, shape[0]))
                parts = _cut(parts, _slices(n, shape[0]))
            else:
                parts = _cut(floats, _slices(n, _size(shape), stride, at))
            vectors.append(parts)
            at += _size(shape)
        u, shares, norms = vectors
        costs = array("d", f["costs"]).tolist()
        columns.append(zip([name] * n, cycles, t_ns, truth, valid, x, schedule, u,
                           _rows(*f["u_applied"]), scalar["gain_cycle"],
                           scalar["terms_used"], scalar["terms_planned"], scalar["guard"],
                           shares, norms, scalar["step_ns"], scalar["event"],
                           costs[0::2], costs[1::2], strict=True))
    if len(columns) == 1:
        return list(columns[0])
    return [row for rows in zip(*columns, strict=True) for row in rows]   # cycle, then vehicle


#: a frame's kind in a column window (a byte a cycle): its bits
FRAME_VALID, FRAME_SCHEDULED = 1, 2
#: a frame's kind → its validity
_VALID_OF_KIND = tuple(bool(kind & FRAME_VALID) for kind in range(4))


def _rows(data: bytes, width: int) -> list[list[float]]:
    """Float64 bytes as rows of ``width`` Python floats."""
    from array import array

    flat = array("d", data).tolist()
    return _cut(flat, _slices(len(flat) // width, width))


def _cut(values: list, slices: tuple[slice, ...]) -> list[list]:
    """The pieces of ``values`` the slices name, in their order (one C-level pass)."""
    return list(map(values.__getitem__, slices))


@functools.lru_cache(maxsize=256)
def _slices(count: int, width: int, stride: int | None = None, offset: int = 0,
            per_block: int = 1) -> tuple[slice, ...]:
    """``count`` slices of ``width`` values: the ``per_block`` consecutive pieces of each
    block of ``stride`` values (default ``width``) from ``offset`` on (a window's layouts
    repeat: made once each)."""
    stride = width * per_block if stride is None else stride
    return tuple(slice(start, start + width)
                 for block in range(count // per_block)
                 for start in range(block * stride + offset,
                                    block * stride + offset + per_block * width, width))


def window_finite(window: dict[str, Any]) -> bool:
    """Whether every number of a column window's rows (:func:`rows_of_columns`) is finite:
    one sum a column (as :func:`_all_finite` decides a row), so that its rows skip their own
    check (:meth:`CycleMessages.row`'s ``finite``). The flight software's floats are summed
    whole, logged or not, and a sum that overflows says no: a False sends every row of the
    window through its own check, which decides the same messages. A frame's schedule slot
    holds 0 where the frame has none, so the column is summed whole too."""
    from array import array

    total = 0.0
    for v in window["vehicles"]:
        total += sum(array("d", v["truth"][0])) + sum(array("d", v["x"][0]))
        total += sum(array("d", v["schedule"]))
        f = v.get("flight")
        if f is not None:
            total += (sum(array("d", f["floats"])) + sum(array("d", f["u_applied"][0]))
                      + sum(array("d", f["costs"])))
    return math.isfinite(total)


def _size(shape: tuple[int, ...]) -> int:
    size = 1
    for d in shape:
        size *= d
    return size

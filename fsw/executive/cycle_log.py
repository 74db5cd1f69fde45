"""The executive's per-cycle history kept compact: rows of fixed-shape fields in two flat arrays.

Kept as objects, each cycle's :class:`~fsw.executive.flight_software.CycleRecord` would hold
three small numpy arrays (~1 KB a cycle: 60 MB over one J2 orbit at 10 Hz). A
:class:`ColumnLog` keeps each row's integers (strings as the code of their first appearance)
packed in one :class:`array.array` of int64 and its float arrays' values in one of float64
(8 bytes a value, amortized growth, no per-cycle objects kept). A row is appended as one
packed struct and one raw copy per float array, outside the measured control step.

:class:`CycleLog` holds the flight software's cycle records and :class:`TelemetryLog` the
telemetry rate group's counter samples. Both are read-only sequences of row objects (a
:class:`~fsw.executive.flight_software.CycleRecord`, a sample of the telemetry's row type:
``log[i]``, ``log[-1]``, ``log[a:b]``, iteration; each row rebuilt on demand) and give whole
columns (:meth:`ColumnLog.column`), which is what the run summaries use. A log is the
executive's own: a run's result holds the executive's logs, not copies.
"""

from __future__ import annotations

import math
import struct
from array import array
from collections.abc import Sequence
from typing import Any, Iterator

import numpy as np

INT, STR = "int", "str"
_F64 = np.dtype(np.float64)


class ColumnLog:
    """Rows of named fields, each ``"int"``, ``"str"`` or a tuple (the shape of a float array).

    Parameters
    ----------
    fields : sequence of (name, kind)
        In row order. Rows are appended with :meth:`push` (integer and string fields, in
        order, then the float arrays, in order).
    """

    def __init__(self, fields: Sequence[tuple[str, str | tuple[int, ...]]]) -> None:
        self.names = tuple(name for name, _ in fields)
        self._kinds = dict(fields)
        self._scalars = [name for name, kind in fields if not isinstance(kind, tuple)]
        self._vectors = [(name, kind) for name, kind in fields if isinstance(kind, tuple)]
        self._sizes = [math.prod(kind) for _, kind in self._vectors]
        self._width = sum(self._sizes)
        self._ints = array("q")
        self._floats = array("d")
        self._codes: dict[str, dict[str, int]] = {n: {} for n in self._scalars
                                                  if self._kinds[n] == STR}
        self._texts: dict[str, list[str]] = {name: [] for name in self._codes}
        self._rows = 0
        self._row = self._row_struct()

    def _row_struct(self) -> struct.Struct:
        return struct.Struct(f"<{len(self._scalars)}q")

    def __getstate__(self) -> dict[str, Any]:       # a Struct does not pickle: rebuilt
        state = dict(self.__dict__)
        del state["_row"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._row = self._row_struct()

    def code(self, name: str, text: str) -> int:
        """The code of string ``text`` in field ``name`` (a new one on its first appearance)."""
        codes = self._codes[name]
        code = codes.get(text)
        if code is None:
            code = codes[text] = len(codes)
            self._texts[name].append(text)
        return code

    def push(self, scalars: tuple[int, ...], *vectors: np.ndarray) -> None:
        """Append one row: its integer fields and string codes (:meth:`code`) in field order,
        then its float64 arrays in field order, each of its field's shape. A row refused (a
        wrong count, shape or dtype, or anything raised on the way) leaves the rows as they
        were (a string code it introduced stays known)."""
        try:
            if len(vectors) != len(self._vectors):
                raise ValueError(f"{len(vectors)} float fields, expected {len(self._vectors)}")
            for (name, kind), values in zip(self._vectors, vectors):
                dtype = values.dtype
                if (dtype is not _F64 and dtype != _F64) or values.shape != kind:
                    raise ValueError(f"field '{name}': {dtype} of shape {values.shape}, "
                                     f"expected float64 of shape {kind}")
        except (ValueError, AttributeError) as exc:
            raise ValueError(f"log row {self._rows}: {exc}") from None
        self._write(scalars, vectors)

    def _write(self, scalars: tuple[int, ...], vectors: tuple[np.ndarray, ...] = ()) -> None:
        """Write one row whose float fields are known to be float64 of their fields' shapes
        (:meth:`push` checks them; the per-cycle appends check their own fields): the one place
        rows are written, rolled back on any failure."""
        try:
            floats = self._floats
            for values in vectors:
                floats.frombytes(values.tobytes())      # C order, whatever the strides
            self._ints.frombytes(self._row.pack(*scalars))
        except BaseException as exc:
            self._refuse(exc)
        self._rows += 1

    def _refuse(self, exc: BaseException) -> None:
        """Roll the row being appended back and raise: a bad value as a ValueError naming the
        row, anything else (an interrupt) as it was."""
        self._rollback()
        if isinstance(exc, (struct.error, ValueError, AttributeError)):
            raise ValueError(f"log row {self._rows}: {exc}") from None
        raise exc

    def _rollback(self) -> None:
        del self._ints[self._rows * len(self._scalars):]
        del self._floats[self._rows * self._width:]

    def __len__(self) -> int:
        return self._rows

    def column(self, name: str) -> np.ndarray | list[str]:
        """A whole field: an int64 array, a list of strings, or a float array (rows, *shape)."""
        kind = self._kinds[name]
        if not isinstance(kind, tuple):
            j = self._scalars.index(name)
            ints = np.frombuffer(self._ints, dtype=np.int64).reshape(self._rows, len(self._scalars))
            values = ints[:, j].copy()
            del ints                                   # the buffer may grow again
            if kind == STR:
                texts = self._texts[name]
                return [texts[c] for c in values.tolist()]
            return values
        j = [n for n, _ in self._vectors].index(name)
        start = sum(self._sizes[:j])
        floats = np.frombuffer(self._floats, dtype=float).reshape(self._rows, self._width)
        values = floats[:, start:start + self._sizes[j]].reshape((self._rows, *kind)).copy()
        del floats
        return values

    def window(self, start: int, stop: int) -> dict[str, Any]:
        """Rows ``start`` … ``stop − 1`` as they are kept (their integers' and floats' bytes)
        with the layout that reads them (field names, float shapes, string tables): plain
        values, for a reader without numpy (the log-writer process:
        ``telemetry.cycle_rows.rows_of_columns``)."""
        n = len(self._scalars)
        return {"scalars": tuple(self._scalars), "vectors": tuple(self._vectors),
                "texts": {name: tuple(texts) for name, texts in self._texts.items()},
                "ints": self._ints[start * n:stop * n].tobytes(),
                "floats": self._floats[start * self._width:stop * self._width].tobytes()}

    def row(self, i: int) -> dict[str, Any]:
        """Row ``i`` (negative from the end): field name → int, string or float array."""
        if not -self._rows <= i < self._rows:
            raise IndexError(f"row {i} of a log of {self._rows}")
        i %= self._rows
        n = len(self._scalars)
        out: dict[str, Any] = {}
        for name, value in zip(self._scalars, self._ints[i * n:(i + 1) * n]):
            out[name] = self._texts[name][value] if name in self._texts else value
        start = i * self._width
        for (name, kind), size in zip(self._vectors, self._sizes):
            out[name] = np.array(self._floats[start:start + size]).reshape(kind)
            start += size
        return out


class _Rows(ColumnLog, Sequence):
    """A :class:`ColumnLog` read as a sequence of row objects (:meth:`_make` builds one)."""

    def _make(self, i: int):
        raise NotImplementedError

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self._make(j) for j in range(*i.indices(len(self)))]
        return self._make(i)

    def __iter__(self) -> Iterator:
        return (self._make(i) for i in range(len(self)))


class CycleLog(_Rows):
    """The flight software's cycle records (:class:`~fsw.executive.flight_software.CycleRecord`), for a
    law of ``n_terms`` series terms and ``m`` controls."""

    def __init__(self, n_terms: int, m: int) -> None:
        super().__init__([("cycle", INT), ("gain_cycle", INT), ("step_ns", INT), ("event", STR),
                          ("terms_planned", INT), ("terms_used", INT), ("guard", STR),
                          ("u", (m,)), ("contributions", (n_terms, m)),
                          ("term_norms", (n_terms,))])
        self._u_shape, self._shares_shape, self._norms_shape = (m,), (n_terms, m), (n_terms,)
        self._event_codes, self._guard_codes = self._codes["event"], self._codes["guard"]

    def add(self, record) -> None:
        """Append one :class:`~fsw.executive.flight_software.CycleRecord` (every cycle: its fields checked
        here at once rather than by :meth:`push`'s loop; anything unusual goes through
        :meth:`push`, which names it)."""
        step = record.step
        u, shares, norms = step.u, step.contributions, step.term_norms
        event, guard = self._event_codes.get(record.event), self._guard_codes.get(step.guard)
        try:
            usual = (event is not None and guard is not None and u.dtype is _F64
                     and shares.dtype is _F64 and norms.dtype is _F64
                     and u.shape == self._u_shape and shares.shape == self._shares_shape
                     and norms.shape == self._norms_shape)
        except AttributeError:                  # not arrays: push names the field
            usual = False
        if usual:
            self._write((record.cycle, record.gain_cycle, record.step_ns, event,
                         record.terms_planned, step.terms_used, guard), (u, shares, norms))
        else:
            self.push((record.cycle, record.gain_cycle, record.step_ns,
                       self.code("event", record.event), record.terms_planned, step.terms_used,
                       self.code("guard", step.guard)), u, shares, norms)

    def _make(self, i: int):
        from fsw.executive.flight_software import CycleRecord, StepResult

        r = self.row(i)
        return CycleRecord(r["cycle"], r["gain_cycle"],
                           StepResult(r["u"], r["contributions"], r["terms_used"],
                                      r["term_norms"], r["guard"]),
                           r["step_ns"], r["event"], r["terms_planned"])


class TelemetryLog(_Rows):
    """The telemetry rate group's counter samples (:class:`~fsw.executive.flight_executive.TelemetrySample`,
    whose fields are all integers but ``mode``)."""

    def __init__(self, row_type: type) -> None:
        self._row_type = row_type
        super().__init__([(name, STR if name == "mode" else INT)
                          for name in row_type.__dataclass_fields__])
        if self.names[2] != "mode":
            raise ValueError(f"telemetry fields {self.names}: expected the mode third")
        self._mode_codes = self._codes["mode"]

    def append(self, cycle: int, t_ns: int, mode: str, *counters: int) -> None:
        """Append one sample, its values in the sample's field order (integers only: written
        without :meth:`push`'s checks of float fields)."""
        code = self._mode_codes.get(mode)
        if code is None:
            code = self.code("mode", mode)
        self._write((cycle, t_ns, code, *counters))

    def _make(self, i: int):
        return self._row_type(**self.row(i))

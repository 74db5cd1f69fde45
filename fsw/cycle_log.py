"""The executive's per-cycle history kept compact: rows of fixed-shape fields in columns.

A run of N cycles used to keep N :class:`~fsw.flight_software.CycleRecord` objects, each with
three small numpy arrays (~1 KB a cycle: 60 MB over one J2 orbit at 10 Hz). A
:class:`ColumnLog` appends each field to a growing :class:`array.array` instead (8 bytes a
value, amortized growth, no per-cycle objects kept): an integer or a string (kept as the code
of its first appearance) per row, or a float array of a fixed shape per row. Appending a row
costs ~0.1 µs a field, outside the measured control step.

:class:`CycleLog` holds the flight software's cycle records and :class:`TelemetryLog` the
telemetry rate group's counter samples. Both read back as sequences of the same row types as
before (``log[i]``, ``log[-1]``, iteration: each row rebuilt on demand) and as whole columns
(:meth:`ColumnLog.column`), which is what the run summaries use.
"""

from __future__ import annotations

from array import array
from typing import Any, Callable, Iterator, Sequence

import numpy as np

INT, STR = "int", "str"


class ColumnLog:
    """Rows of named fields, each ``"int"``, ``"str"`` or a tuple (the shape of a float array).

    Parameters
    ----------
    fields : sequence of (name, kind)
        In row order.
    """

    def __init__(self, fields: Sequence[tuple[str, str | tuple[int, ...]]]) -> None:
        self.names = tuple(name for name, _ in fields)
        self._kinds = {name: kind for name, kind in fields}
        self._data = {name: array("d" if isinstance(kind, tuple) else "q")
                      for name, kind in fields}
        self._codes: dict[str, dict[str, int]] = {name: {} for name, kind in fields
                                                  if kind == STR}
        self._texts: dict[str, list[str]] = {name: [] for name in self._codes}
        self._rows = 0
        self._put: list[Callable[[Any], None]] = [self._putter(name, kind)
                                                  for name, kind in fields]

    def _putter(self, name: str, kind: str | tuple[int, ...]) -> Callable[[Any], None]:
        column = self._data[name]
        if kind == INT:
            return column.append
        if kind == STR:
            codes, texts = self._codes[name], self._texts[name]

            def put_text(text: str) -> None:
                code = codes.get(text)
                if code is None:
                    code = codes[text] = len(texts)
                    texts.append(text)
                column.append(code)
            return put_text
        size = int(np.prod(kind, dtype=np.int64))

        def put_floats(values: np.ndarray) -> None:
            if values.size != size or values.dtype != np.float64:
                raise ValueError(f"field '{name}': {values.size} values of {values.dtype}, "
                                 f"expected float64 of shape {kind}")
            column.frombytes(values.tobytes())          # C order, whatever the strides
        return put_floats

    def append(self, *values: Any) -> None:
        """Append one row, its values in field order; a row refused (a value of the wrong
        shape) leaves the log as it was."""
        try:
            for put, value in zip(self._put, values):
                put(value)
        except Exception:
            for name in self.names:                  # drop the part of the row appended
                kind = self._kinds[name]
                size = int(np.prod(kind, dtype=np.int64)) if isinstance(kind, tuple) else 1
                del self._data[name][self._rows * size:]
            raise
        self._rows += 1

    def __len__(self) -> int:
        return self._rows

    def column(self, name: str) -> np.ndarray | list[str]:
        """A whole field: an int64 array, a list of strings, or a float array (rows, *shape)."""
        kind, data = self._kinds[name], self._data[name]
        if kind == STR:
            texts = self._texts[name]
            return [texts[c] for c in data]
        values = np.frombuffer(data, dtype=np.int64 if kind == INT else float).copy()
        return values if kind == INT else values.reshape((self._rows, *kind))

    def row(self, i: int) -> tuple:
        """Row ``i`` (negative from the end) as a tuple of ints, strings and float arrays."""
        if not -self._rows <= i < self._rows:
            raise IndexError(f"row {i} of a log of {self._rows}")
        i %= self._rows
        out = []
        for name in self.names:
            kind, data = self._kinds[name], self._data[name]
            if kind == INT:
                out.append(data[i])
            elif kind == STR:
                out.append(self._texts[name][data[i]])
            else:
                size = int(np.prod(kind, dtype=np.int64))
                out.append(np.array(data[i * size:(i + 1) * size]).reshape(kind))
        return tuple(out)


class CycleLog(ColumnLog):
    """The flight software's cycle records (:class:`~fsw.flight_software.CycleRecord`), for a
    law of ``n_terms`` series terms and ``m`` controls."""

    def __init__(self, n_terms: int, m: int) -> None:
        super().__init__([("cycle", INT), ("gain_cycle", INT), ("step_ns", INT), ("event", STR),
                          ("terms_planned", INT), ("terms_used", INT), ("guard", STR),
                          ("u", (m,)), ("contributions", (n_terms, m)),
                          ("term_norms", (n_terms,))])

    def add(self, record) -> None:
        """Append one :class:`~fsw.flight_software.CycleRecord`."""
        step = record.step
        self.append(record.cycle, record.gain_cycle, record.step_ns, record.event,
                    record.terms_planned, step.terms_used, step.guard, step.u,
                    step.contributions, step.term_norms)

    def __getitem__(self, i: int):
        from fsw.flight_software import CycleRecord, StepResult

        cycle, gain_cycle, step_ns, event, planned, used, guard, u, contrib, norms = self.row(i)
        return CycleRecord(cycle, gain_cycle, StepResult(u, contrib, used, norms, guard),
                           step_ns, event, planned)

    def __iter__(self) -> Iterator:
        return (self[i] for i in range(len(self)))


class TelemetryLog(ColumnLog):
    """The telemetry rate group's counter samples (:class:`~fsw.executive.TelemetrySample`)."""

    def __init__(self, row_type: type) -> None:
        self._row_type = row_type
        super().__init__([(name, STR if name == "mode" else INT)
                          for name in row_type.__dataclass_fields__])

    def __getitem__(self, i: int):
        return self._row_type(*self.row(i))

    def __iter__(self) -> Iterator:
        return (self[i] for i in range(len(self)))

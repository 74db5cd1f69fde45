"""The executive's compact history: the same records and samples back as were kept."""

from __future__ import annotations

import numpy as np
import pytest

from fsw.executive.cycle_log import CycleLog, TelemetryLog
from fsw.executive.flight_executive import TelemetrySample
from fsw.executive.flight_software import CycleRecord
from fsw.laws.base import StepResult


def _record(i: int, rng: np.random.Generator) -> CycleRecord:
    contributions = rng.standard_normal((3, 2))
    step = StepResult(contributions.sum(axis=0), contributions, 1 + i % 3,
                      np.abs(rng.standard_normal(3)), ("none", "truncated", "held")[i % 3])
    return CycleRecord(i, 2 * i, step, 1000 + i, ("none", "invalid_input")[i % 2], 3)


def _logged(count: int, seed: int) -> tuple[list[CycleRecord], CycleLog]:
    rng = np.random.default_rng(seed)
    kept = [_record(i, rng) for i in range(count)]
    log = CycleLog(3, 2)
    for r in kept:
        log.add(r)
    return kept, log


def test_records_come_back_as_kept() -> None:
    kept, log = _logged(50, 4)
    assert len(log) == 50
    for a, b in zip(kept, log):
        assert (a.cycle, a.gain_cycle, a.step_ns, a.event, a.terms_planned) == \
               (b.cycle, b.gain_cycle, b.step_ns, b.event, b.terms_planned)
        assert a.step.guard == b.step.guard and a.step.terms_used == b.step.terms_used
        for x, y in ((a.step.u, b.step.u), (a.step.contributions, b.step.contributions),
                     (a.step.term_norms, b.step.term_norms)):
            assert x.shape == y.shape and np.array_equal(x, y)     # the same bits
    assert log[-1].cycle == 49 and log[-50].cycle == 0
    with pytest.raises(IndexError, match="row 50 of a log of 50"):
        log[50]


def test_columns_are_the_whole_fields() -> None:
    kept, log = _logged(20, 5)
    assert log.column("step_ns").dtype == np.int64
    assert log.column("step_ns").tolist() == [r.step_ns for r in kept]
    assert log.column("event") == [r.event for r in kept]
    assert log.column("guard") == [r.step.guard for r in kept]
    assert np.array_equal(log.column("contributions"),
                          np.array([r.step.contributions for r in kept]))
    assert log.column("u").shape == (20, 2)
    empty = CycleLog(3, 2)
    assert empty.column("u").shape == (0, 2) and empty.column("event") == []


def test_a_row_of_the_wrong_shape_is_refused_by_name() -> None:
    log = CycleLog(3, 2)
    good = _record(0, np.random.default_rng(6))
    log.add(good)
    step = good.step
    bad = {"term_norms": step._replace(term_norms=np.zeros(2)),            # the last field
           "contributions": step._replace(contributions=step.contributions.T.copy()),
           "u": step._replace(u=np.zeros(2, dtype=np.int64)),
           "u ": step._replace(u=np.zeros(2, dtype=">f8"))}                # not native order
    for field, wrong in bad.items():
        with pytest.raises(ValueError, match=f"log row 1: field '{field.strip()}'"):
            log.add(good._replace(step=wrong))
    log.add(good._replace(cycle=1))               # the refused rows left nothing behind
    assert len(log) == 2 and log.column("cycle").tolist() == [0, 1]
    assert np.array_equal(log[1].step.u, good.step.u)


def test_a_failure_on_the_way_leaves_the_rows_aligned() -> None:
    kept, log = _logged(3, 8)
    held = memoryview(log._floats)               # an export: the float array cannot grow
    with pytest.raises(BufferError):
        log.add(kept[0])
    held.release()
    log.add(kept[1])
    assert len(log) == 4 and log.column("cycle").tolist() == [0, 1, 2, 1]
    assert np.array_equal(log[3].step.contributions, kept[1].step.contributions)


def test_logs_slice_pickle_and_are_sequences() -> None:
    import pickle
    from collections.abc import Sequence

    kept, log = _logged(10, 9)
    assert isinstance(log, Sequence)
    assert [r.cycle for r in log[-3:]] == [7, 8, 9] and log[::4][1].cycle == 4
    back = pickle.loads(pickle.dumps(log))
    assert [r.step_ns for r in back] == [r.step_ns for r in kept]
    back.add(kept[0])                            # and it still takes rows
    assert len(back) == 11 and len(log) == 10


def test_telemetry_samples_come_back_as_kept() -> None:
    log = TelemetryLog(TelemetrySample)
    log.append(0, 0, "boot", 1, 0, 0, 7, 7, 1)
    log.append(10, 10_000, "active", 11, 2, 1, 9, 8, 3)
    assert list(log) == [TelemetrySample(0, 0, "boot", 1, 0, 0, 7, 7, 1),
                         TelemetrySample(10, 10_000, "active", 11, 2, 1, 9, 8, 3)]
    assert log.column("mode") == ["boot", "active"]


def test_a_refused_telemetry_sample_leaves_nothing_behind() -> None:
    log = TelemetryLog(TelemetrySample)
    log.append(0, 0, "boot", 1, 0, 0, 7, 7, 1)
    with pytest.raises(ValueError, match="log row 1"):
        log.append(1, 10, "active", 2, 0, 0, 7, 7, "one")       # not an integer
    with pytest.raises(ValueError, match="log row 1"):
        log.append(1, 10, "active", 2, 0, 0, 7, 7)              # a counter short
    log.append(1, 10, "safe", 2, 0, 0, 7, 7, 2)
    assert [s.mode for s in log] == ["boot", "safe"] and log.column("cycle").tolist() == [0, 1]


def test_a_record_whose_fields_are_not_arrays_is_refused_by_name() -> None:
    kept, log = _logged(2, 11)
    bad = kept[0]._replace(step=kept[0].step._replace(u=[0.0, 1.0]))
    with pytest.raises(ValueError, match="log row 2"):
        log.add(bad)
    assert len(log) == 2


def test_string_codes_stay_one_table_through_a_pickle() -> None:
    import pickle

    kept, log = _logged(4, 10)
    back = pickle.loads(pickle.dumps(log))
    assert back._event_codes is back._codes["event"] and back._guard_codes is back._codes["guard"]
    new = kept[0]._replace(event="stale_input", step=kept[0].step._replace(guard="held"))
    back.add(new)                               # a new event code, then the same again
    back.add(new._replace(cycle=5))
    assert back.column("event")[-3:] == [kept[3].event, "stale_input", "stale_input"]
    assert back[-1].step.guard == "held" and log.column("event") == [r.event for r in kept]

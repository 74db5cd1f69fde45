"""``thetad verify LOG``: deterministic re-execution of the flight software against its log.

Rebuilds the flight software from the logged configuration and the gain table attached to the
log (refusing it when its hash differs from the logged one), feeds it the logged sensor frames in
order, and compares every command bit for bit. The decisions that depended on wall-clock time are
replayed from the log, not re-taken: the anytime plan (``terms_planned``) and the overrun holds
(``event = overrun_hold``). Limits: see docs/replay.md.
"""

from __future__ import annotations

import json
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from config.assembly import build_flight
from config.plan import plan_of
from fsw.executive.budget import CycleBudget
from fsw.gains import table as gain_table
from fsw.interfaces import SensorFrame
from replay.log_reader import LogError, RunLog
from replay.log_scenario import scenario_of


@dataclass
class Mismatch:
    """The first command that differs."""

    cycle: int
    field: str
    logged: float
    replayed: float


class ReplayBudget(CycleBudget):
    """A budget that replays the logged per-cycle decisions instead of measuring time."""

    def __init__(self, budget_ns: int, planned: list[int], held: list[bool]) -> None:
        # non-zero estimates: the flight software skips its boot-time calibration, whose plan
        # this budget would never use (the logged plan is replayed)
        super().__init__(budget_ns, "anytime", base_ns=1, per_term_ns=1)
        self._planned = planned
        self._held = held
        self._i = 0

    def plan_terms(self, n_terms: int) -> int:
        k = min(self._i, len(self._planned) - 1)
        return self._planned[k] or n_terms

    def record(self, cycle: int, step_ns: int, terms_planned: int, terms_configured: int) -> bool:
        held = self._held[min(self._i, len(self._held) - 1)]
        self._i += 1
        return held


def verify_log(log: RunLog, rtol: float = 0.0) -> tuple[int, Mismatch | None, dict[str, Any]]:
    """Re-execute the logged run; returns (cycles compared, first mismatch or None, details).

    Every command is compared bit for bit (``rtol = 0``, the default), or, to compare a log
    against another software version, to a relative tolerance ``rtol``: a command matches when
    |logged − replayed| ≤ rtol · max(|logged|, |replayed|). ``details`` has
    ``max_rel_diff``, the largest relative difference seen.

    Raises
    ------
    LogError
        When the log lacks what replay needs (configuration, gain table, channels).
    GainTableError
        When the attached gain table's hash differs from the logged one.
    """
    run = log.run
    for key in ("config", "gain_table_hash"):
        if key not in run:
            raise LogError(f"log '{log.path}': run metadata has no '{key}'")
    if "gains.npz" not in log.attachments:
        if not log.complete:
            raise LogError(f"log '{log.path}' is incomplete ({log.error}) and was cut before "
                           f"its gain table: there is nothing to re-execute")
        raise LogError(f"log '{log.path}': no gain table attached")
    for topic in ("/fsw/sensor", "/fsw/command", "/fsw/terms", "/fsw/timing"):
        if not log.messages.get(topic):
            raise LogError(f"log '{log.path}': channel {topic} missing or empty")
    scenario = scenario_of(log)         # no code the log names is run (replay.log_scenario)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "gains.npz"
        path.write_bytes(log.attachments["gains.npz"])
        table = gain_table.load(path, expected_hash=run["gain_table_hash"])
    streams = _by_vehicle(log)
    segment = build_flight(plan_of(scenario), table, lambda vehicle, budget_ns: ReplayBudget(
        budget_ns, *_replayed_decisions(streams.get(vehicle, {}))))
    controlled, observed = list(segment.controlled), list(segment.observed)
    u_names = list(scenario.plant.control_names)
    n = min(min(len(streams.get(v, {}).get("/fsw/sensor", [])) for v in observed),
            min(len(streams.get(v, {}).get("/fsw/command", [])) for v in controlled))
    if n == 0:
        missing = [v for v in observed if not streams.get(v, {}).get("/fsw/sensor")]
        raise LogError(f"log '{log.path}': no cycle has every vehicle's frame and command "
                       f"(no frames of {missing}): there is nothing to re-execute"
                       if missing else f"log '{log.path}': no cycle to re-execute")
    worst = 0.0
    estimated = [v for v in controlled if streams.get(v, {}).get("/fsw/estimate")
                 and segment.executives[v].fsw.estimator is not None]
    for i in range(n):
        frames = {v: _frame(streams[v]["/fsw/sensor"][i]) for v in observed}
        replayed = {v: c.u for v, c in segment.step(frames).items()}
        mismatch = _estimates_mismatch(streams, segment, estimated, i, rtol)
        if mismatch is not None:                 # the estimate the law flew on, to the bit
            return i, mismatch, {}
        for v in controlled:
            logged_msg = streams[v]["/fsw/command"][i]
            for j, name in enumerate(u_names):
                logged, again = logged_msg["u"][name], float(replayed[v][j])
                same = logged is not None and (np.float64(logged).tobytes()
                                               == np.float64(again).tobytes())
                if not same and logged is not None and rtol > 0.0:
                    scale = max(abs(logged), abs(again))
                    rel = abs(logged - again) / scale if scale > 0 else 0.0
                    same = bool(rel <= rtol)           # NaN differences never match
                    worst = max(worst, rel) if same else worst
                if not same:
                    field = f"u.{name}" if v is None else f"{v}.u.{name}"
                    return i, Mismatch(int(logged_msg["cycle"]), field, logged, again), {}
    return n, None, {"gain_table_hash": table.content_hash, "vehicles": len(controlled),
                     "commands_compared": n * len(controlled), "rtol": rtol,
                     "max_rel_diff": worst,
                     "estimates_compared": sum(min(n, len(streams[v]["/fsw/estimate"]))
                                               for v in estimated)}


def _estimates_mismatch(streams, segment, estimated: list, i: int,
                        rtol: float) -> Mismatch | None:
    """The first of cycle ``i``'s logged estimates (of the vehicles ``estimated``) that the
    re-executed estimator did not give (to the bit, or to ``rtol`` when it is positive)."""
    for v in estimated:
        logged = streams[v]["/fsw/estimate"]
        if i < len(logged):
            mismatch = _estimate_mismatch(logged[i], segment.executives[v].fsw.estimates[-1].x,
                                          v, rtol)
            if mismatch is not None:
                return mismatch
    return None


def _estimate_mismatch(logged: dict[str, Any], again: np.ndarray, vehicle,
                       rtol: float) -> Mismatch | None:
    """The first entry of a re-executed estimate that is not the logged one's, or None."""
    for j, (name, value) in enumerate(logged["x"].items()):
        here = float(again[j])
        if value is None:                       # the log's null: a NaN estimate (not seeded yet)
            same = bool(np.isnan(here))
        else:
            same = np.float64(value).tobytes() == np.float64(here).tobytes()
        if not same and value is not None and rtol > 0.0:
            scale = max(abs(value), abs(here))
            same = bool((abs(value - here) / scale if scale > 0 else 0.0) <= rtol)
        if not same:
            field = f"x_hat.{name}" if vehicle is None else f"{vehicle}.x_hat.{name}"
            return Mismatch(int(logged["cycle"]), field, value, here)
    return None


def _by_vehicle(log: RunLog) -> dict[str | None, dict[str, list[dict[str, Any]]]]:
    """Messages of the flight channels by vehicle (None for single-vehicle runs), cycle order."""
    out: dict[str | None, dict[str, list[dict[str, Any]]]] = {}
    for topic in ("/fsw/sensor", "/fsw/command", "/fsw/terms", "/fsw/timing", "/fsw/estimate"):
        for m in log.messages.get(topic, []):
            out.setdefault(m.get("vehicle"), {}).setdefault(topic, []).append(m)
    for streams in out.values():
        for msgs in streams.values():
            msgs.sort(key=lambda m: m["cycle"])
    return out


def _replayed_decisions(streams: dict[str, list[dict[str, Any]]]
                        ) -> tuple[list[int], list[bool]]:
    """The logged anytime plan and overrun holds of one vehicle, cycle by cycle."""
    return ([m["terms_planned"] for m in streams.get("/fsw/terms", [])] or [0],
            [m["event"] == "overrun_hold" for m in streams.get("/fsw/timing", [])] or [False])


def _frame(f: dict[str, Any]) -> SensorFrame:
    """The logged frame (a schedule value logged as null was not finite: NaN; absent: a
    time-scheduled plant's, None)."""
    x = np.array([np.nan if v is None else v for v in f["x"].values()], dtype=float)
    schedule = f.get("schedule")
    if "schedule" in f and schedule is None:
        schedule = float("nan")
    return SensorFrame(int(f["t_ns"]), x, bool(f["valid"]), schedule)


#: the kernel-report entries that decide a run's last bits (:func:`fsw.runtime.portable_kernels.kernel_report`)
NUMERIC_KEYS = ("machine", "blas", "numpy", "scipy", "numba", "numpy_disabled")


def numerics_differences(log: RunLog) -> dict[str, tuple[str, str]] | None:
    """Where the numeric kernels the log was recorded with differ from this process's: entry →
    (logged, here); None when the log does not say (recorded before ``run.numerics`` existed).
    Any difference can change the last bits of a command: compare such a log with ``rtol``."""
    from fsw.runtime.portable_kernels import kernel_report

    logged = log.run.get("numerics")
    if not logged:
        return None
    logged_report, here = json.loads(logged), kernel_report()
    # numba is reported only where it was loaded: compared only when both sides have it
    return {k: (logged_report.get(k, ""), here.get(k, "")) for k in NUMERIC_KEYS
            if logged_report.get(k, "") != here.get(k, "")
            and not (k == "numba" and not (logged_report.get(k) and here.get(k)))}

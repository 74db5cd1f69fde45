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

from fsw.budget import CycleBudget
from fsw.executive import FlightExecutive
from fsw.flight_software import FlightSoftware
from fsw.gains import table as gain_table
from fsw.interfaces import SensorFrame
from replay.log_reader import LogError, RunLog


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
        super().__init__(budget_ns, "anytime")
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


def _scenario_source(run: dict[str, str]) -> str:
    from sim.scenario import builtin_names

    source = run.get("source", "")
    if source.endswith(".toml") and "/" not in source and source[:-5] in builtin_names():
        return source[:-5]
    return source


def verify_log(log: RunLog) -> tuple[int, Mismatch | None, dict[str, Any]]:
    """Re-execute the logged run; returns (cycles compared, first mismatch or None, details).

    Raises
    ------
    LogError
        When the log lacks what replay needs (configuration, gain table, channels).
    GainTableError
        When the attached gain table's hash differs from the logged one.
    """
    from sim.harness import _optional_rate, flight_period_ns, settings_of
    from sim.scenario import load_scenario

    run = log.run
    for key in ("config", "gain_table_hash"):
        if key not in run:
            raise LogError(f"log '{log.path}': run metadata has no '{key}'")
    if "gains.npz" not in log.attachments:
        raise LogError(f"log '{log.path}': no gain table attached")
    for topic in ("/fsw/sensor", "/fsw/command", "/fsw/terms", "/fsw/timing"):
        if not log.messages.get(topic):
            raise LogError(f"log '{log.path}': channel {topic} missing or empty")
    config = json.loads(run["config"])
    scenario = load_scenario(_scenario_source(run), config)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "gains.npz"
        path.write_bytes(log.attachments["gains.npz"])
        table = gain_table.load(path, expected_hash=run["gain_table_hash"])
    plant = scenario.plant
    frames = sorted(log.messages["/fsw/sensor"], key=lambda m: m["cycle"])
    commands = sorted(log.messages["/fsw/command"], key=lambda m: m["cycle"])
    terms = sorted(log.messages["/fsw/terms"], key=lambda m: m["cycle"])
    timing = sorted(log.messages["/fsw/timing"], key=lambda m: m["cycle"])
    period_ns = flight_period_ns(scenario)
    budget = ReplayBudget(scenario.budget_ns_for(period_ns), [m["terms_planned"] for m in terms],
                          [m["event"] == "overrun_hold" for m in timing])
    fsw = FlightSoftware(plant, table, scenario["controller"], settings_of(scenario), budget=budget)
    executive = FlightExecutive(fsw, _optional_rate(scenario, "telemetry_rate"),
                                _optional_rate(scenario, "mode_rate"),
                                scenario["safe_after_invalid"], period_ns=period_ns)
    names = list(frames[0]["x"].keys())
    u_names = list(plant.control_names)
    n = min(len(frames), len(commands))
    for i in range(n):
        f = frames[i]
        x = np.array([np.nan if f["x"][k] is None else f["x"][k] for k in names], dtype=float)
        frame = SensorFrame(int(f["t_ns"]), x, bool(f["valid"]), f.get("schedule"))
        replayed = executive.tick(frame).u
        for j, name in enumerate(u_names):
            logged = commands[i]["u"][name]
            if logged is None or np.float64(logged).tobytes() != np.float64(replayed[j]).tobytes():
                return i, Mismatch(int(commands[i]["cycle"]), f"u.{name}", logged, float(replayed[j])), {}
    return n, None, {"gain_table_hash": table.content_hash}

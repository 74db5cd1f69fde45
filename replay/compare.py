"""``thetad compare LOG_A LOG_B``: a side-by-side table of two runs (costs, outcomes, timing)."""

from __future__ import annotations

from typing import Any

from replay.export import flatten
from replay.inspect_log import inspect_log
from replay.log_reader import RunLog

KEYS = ("scenario", "controller", "cycles", "dt", "cost_terms", "timing")


def compare_logs(a: RunLog, b: RunLog) -> list[tuple[str, Any, Any]]:
    """Rows (quantity, value in A, value in B) over the comparable keys of both inspections."""
    ia, ib = inspect_log(a), inspect_log(b)
    keys = [*KEYS[:5], *dict.fromkeys(ia.get("outcome_tables", []) + ib.get("outcome_tables", [])),
            *KEYS[5:]]                      # the scenario's outcome tables before the timing
    fa = flatten({k: ia[k] for k in keys if k in ia})
    fb = flatten({k: ib[k] for k in keys if k in ib})
    return [(k, fa.get(k), fb.get(k)) for k in dict.fromkeys([*fa, *fb])
            if ".requirement" not in k]     # the requirement limits are the same in both


def format_compare(rows: list[tuple[str, Any, Any]], names: tuple[str, str]) -> str:
    """Plain-text table with a B/A ratio where both are non-zero numbers."""
    def fmt(v: Any) -> str:
        return f"{v:.6g}" if isinstance(v, float) else str(v)

    lines = [f"{'quantity':<34} {names[0]:>20} {names[1]:>20} {'B/A':>10}"]
    for key, va, vb in rows:
        ratio = ""
        if isinstance(va, (int, float)) and isinstance(vb, (int, float)) and not isinstance(va, bool) \
                and va not in (0, None):
            ratio = f"{vb / va:.4g}"
        lines.append(f"{key:<34} {fmt(va):>20} {fmt(vb):>20} {ratio:>10}")
    return "\n".join(lines)

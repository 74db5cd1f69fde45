"""``thetad compare LOG_A LOG_B``: a side-by-side table of two runs (costs, outcomes, timing)."""

from __future__ import annotations

from typing import Any

from replay.export import flatten
from replay.inspect_log import inspect_log
from replay.log_reader import RunLog

KEYS = ("scenario", "controller", "cycles", "dt", "cost", "cost_terms", "final_state", "timing")


def compare_logs(a: RunLog, b: RunLog) -> list[tuple[str, Any, Any]]:
    """Rows (quantity, value in A, value in B) over the comparable keys of both inspections:
    the headline numbers first (J, its parts, the final state), then the scenario's outcome
    tables, then the timing."""
    ia, ib = inspect_log(a), inspect_log(b)
    keys = [*KEYS[:7], *dict.fromkeys(ia.get("outcome_tables", []) + ib.get("outcome_tables", [])),
            *KEYS[7:]]                      # the scenario's outcome tables before the timing
    fa = flatten({k: ia[k] for k in keys if k in ia})
    fb = flatten({k: ib[k] for k in keys if k in ib})
    return [(k, fa.get(k), fb.get(k)) for k in dict.fromkeys([*fa, *fb])
            if ".requirement" not in k]     # the requirement limits are the same in both


def format_compare(rows: list[tuple[str, Any, Any]], names: tuple[str, str]) -> str:
    """Plain-text table with a B/A ratio where both are non-zero numbers."""
    def fmt(v: Any) -> str:
        return f"{v:.6g}" if isinstance(v, float) else str(v)

    def fit(text: str, width: int) -> str:   # a long path keeps its end (the file's name)
        return text if len(text) <= width else "…" + text[-(width - 1):]

    kw = min(max([len("quantity")] + [len(k) for k, _, _ in rows]), COLUMNS["quantity"])
    vw = COLUMNS["value"]
    lines = [f"{'quantity':<{kw}} {fit(names[0], vw):>{vw}} {fit(names[1], vw):>{vw}} {'B/A':>8}"]
    for key, va, vb in rows:
        ratio = ""
        if isinstance(va, (int, float)) and isinstance(vb, (int, float)) and not isinstance(va, bool) \
                and va not in (0, None):
            ratio = f"{vb / va:.4g}"
        lines.append(f"{fit(key, kw):<{kw}} {fit(fmt(va), vw):>{vw}} {fit(fmt(vb), vw):>{vw}} "
                     f"{ratio:>8}")
    return "\n".join(lines)


#: Column widths of the text table: at most 30 + 2 × 18 + 8 + 3 spaces = 77 columns, so that it
#: fits an 80-column terminal.
COLUMNS = {"quantity": 30, "value": 18}

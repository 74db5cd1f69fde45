"""A log's per-cycle series, aligned by cycle (what the plots and the figure sets draw)."""

from __future__ import annotations

import numpy as np

from replay.log_reader import RunLog


def aligned_series(log: RunLog, vehicle: str | None = None
                   ) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """(t s, truth states, commands) of the cycles that have both a truth state and a command
    (a cut log may hold one more of either), in cycle order; a flight process's own log (no
    truth) gives its sensor frames as the states."""
    topic, field = (("/truth/state", "state") if log.messages.get("/truth/state")
                    else ("/fsw/sensor", "x"))
    truth = {m["cycle"]: m for m in log.messages.get(topic, []) if m.get("vehicle") == vehicle}
    cmds = {m["cycle"]: m for m in log.messages.get("/fsw/command", [])
            if m.get("vehicle") == vehicle}
    cycles = sorted(set(truth) & set(cmds))
    t = np.array([truth[k]["t_ns"] for k in cycles], dtype=float) / 1e9

    def columns(rows: list[dict], key: str) -> dict[str, np.ndarray]:
        names = list(rows[0][key]) if rows else []
        return {n: np.array([np.nan if r[key][n] is None else r[key][n] for r in rows])
                for n in names}
    return (t, columns([truth[k] for k in cycles], field),
            columns([cmds[k] for k in cycles], "u"))

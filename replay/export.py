"""``thetad export LOG --format csv|parquet --out DIR``: one table per channel.

Each message becomes a row; nested fields are flattened to dotted column names (``u.u1``,
``contributions[1][0]``). Columns keep the JSON types (null for non-finite values).
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

from replay.log_reader import RunLog


def flatten(obj: Any, prefix: str = "", out: dict[str, Any] | None = None) -> dict[str, Any]:
    """``{"u": {"u1": 1}, "c": [[2]]}`` → ``{"u.u1": 1, "c[0][0]": 2}``."""
    out = {} if out is None else out
    if isinstance(obj, dict):
        for k, v in obj.items():
            flatten(v, f"{prefix}.{k}" if prefix else str(k), out)
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            flatten(v, f"{prefix}[{i}]", out)
    else:
        out[prefix] = obj
    return out


def channel_tables(log: RunLog) -> dict[str, list[dict[str, Any]]]:
    """Rows per topic, sorted by cycle."""
    return {topic: [flatten(m) for m in sorted(msgs, key=lambda m: (m.get("cycle", 0), m.get("t_ns", 0)))]
            for topic, msgs in log.messages.items()}


def export_log(log: RunLog, out_dir: Path, fmt: str) -> list[Path]:
    """Write one file per channel; returns the paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for topic, rows in channel_tables(log).items():
        if not rows:
            continue
        columns = list(dict.fromkeys(k for row in rows for k in row))
        stem = topic.strip("/").replace("/", "_")
        if fmt == "csv":
            path = out_dir / f"{stem}.csv"
            with open(path, "w", newline="") as fh:
                writer = csv.DictWriter(fh, fieldnames=columns)
                writer.writeheader()
                for row in rows:
                    writer.writerow({k: ("" if row.get(k) is None else repr(row[k])
                                         if isinstance(row.get(k), float) else row.get(k))
                                     for k in columns})
        else:
            import pyarrow as pa
            import pyarrow.parquet as pq

            path = out_dir / f"{stem}.parquet"
            table = pa.table({k: [row.get(k) for row in rows] for k in columns})
            pq.write_table(table, path)
        written.append(path)
    return written

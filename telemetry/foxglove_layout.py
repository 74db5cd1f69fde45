"""Foxglove layouts for thetad logs: a Plot panel per group of signals (truth states, commands,
each θ-D term's norm, the control-step time against its budget), in the layout JSON that
Foxglove's "Import layout" reads.

A layout is made from the names a log's messages carry (:func:`layout_for_names`); the built-in
scenarios' layouts ship in ``telemetry/layouts/<scenario>.json`` (docs/telemetry.md), and
``thetad layout LOG --out FILE.json`` writes one for any log.
"""

from __future__ import annotations

import json
from typing import Sequence


def _plot(title: str, paths: Sequence[str]) -> dict:
    return {"title": title, "paths": [{"value": p, "enabled": True, "timestampMethod": "receiveTime"}
                                      for p in paths],
            "showXAxisLabels": True, "showYAxisLabels": True, "showLegend": True,
            "legendDisplay": "floating", "isSynced": True, "xAxisVal": "timestamp"}


def layout_for_names(truth_names: Sequence[str], control_names: Sequence[str],
                     n_terms: int, truth_topic: str = "/truth/state",
                     truth_field: str = "state") -> dict:
    """The layout of a single-vehicle log with these truth-state and command names."""
    panels = {
        "Plot!states": _plot("truth state", [f"{truth_topic}.{truth_field}.{n}"
                                             for n in truth_names]),
        "Plot!commands": _plot("commands", [f"/fsw/command.u.{n}" for n in control_names]),
        "Plot!terms": _plot("θ-D term norms", [f"/fsw/terms.term_norms[{i}]"
                                               for i in range(n_terms)]),
        "Plot!timing": _plot("control-step time (ns) and budget",
                             ["/fsw/timing.step_ns", "/fsw/timing.budget_ns"]),
    }
    return {
        "configById": panels,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1.0},
        "layout": {"direction": "column",
                   "first": {"direction": "row", "first": "Plot!states", "second": "Plot!commands"},
                   "second": {"direction": "row", "first": "Plot!terms", "second": "Plot!timing"}},
    }


def referenced_topics_and_fields(layout: dict) -> list[tuple[str, str]]:
    """(topic, field path) of every series a layout plots (for checking it against a log)."""
    out = []
    for panel in layout["configById"].values():
        for path in panel.get("paths", []):
            topic, _, field = path["value"].partition(".")
            out.append((topic, field))
    return out


def dumps(layout: dict) -> str:
    """The layout as the file Foxglove imports."""
    return json.dumps(layout, indent=2, ensure_ascii=False) + "\n"

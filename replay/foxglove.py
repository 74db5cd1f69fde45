"""A Foxglove layout for a log (``thetad layout LOG --out FILE.json``), from the names its
messages carry (:mod:`telemetry.foxglove_layout`)."""

from __future__ import annotations

from replay.log_reader import LogError, RunLog
from telemetry.foxglove_layout import layout_for_names


def layout_of(log: RunLog) -> dict:
    """The layout of a single-vehicle log (a flight process's own log plots its sensor frames
    as the states).

    Raises
    ------
    LogError
        When the log has no commands, or is a multi-vehicle (consensus) log.
    """
    commands = log.messages.get("/fsw/command", [])
    if not commands:
        raise LogError(f"log '{log.path}': no /fsw/command messages to lay out")
    if any("vehicle" in m for m in commands[:1]):
        raise LogError(f"log '{log.path}': a multi-vehicle log; layouts are for one vehicle")
    topic, field = (("/truth/state", "state") if log.messages.get("/truth/state")
                    else ("/fsw/sensor", "x"))
    first = log.messages[topic][0][field]
    terms = log.messages.get("/fsw/terms", [{}])[0].get("term_norms", [])
    return layout_for_names(list(first), list(commands[0]["u"]), len(terms), topic, field)

"""Logs of older thetad versions, replayed as they were made: a migration table, not legacy
values in the scenario.

A log records its configuration's version (``run.config_version``,
:data:`config.scenario.CONFIG_VERSION`; a log without one is version 1). A key added to the
scenario since, whose default would change what the run does, is entered in :data:`ADDED` with
the version that added it and the value that reproduces runs made before it: a log older than
that version replays with that value. A log at or past that version must carry the key itself
(every log records every key): one that does not is refused, not filled in.
"""

from __future__ import annotations

from typing import Any

from config.scenario import CONFIG_VERSION

#: key -> (the config version that added it, the value that reproduces runs made before it)
ADDED: dict[str, tuple[int, Any]] = {
    "time_to_go": (2, "row"),             # T0 at the nearest row's time-to-go
    "discrete_freeze": (2, "start"),      # the discrete laws froze A(x), B(x) at the interval's start
    "truth_kernel": (2, "numpy"),         # the readable truths
    "model_kernel": (2, "numpy"),         # the flight model's numpy methods
    "sdc_kernel": (2, "numpy"),           # the plant's A and B called from Python
}


class MigrationError(ValueError):
    """A logged configuration that no migration makes whole (named)."""


def version_of(recorded: str | None) -> int:
    """A log's configuration version from its ``run.config_version`` (None: version 1).

    Raises
    ------
    MigrationError
        Not a whole number from 1 to this thetad's :data:`~config.scenario.CONFIG_VERSION`.
    """
    if recorded is None:
        return 1
    try:
        version = int(recorded)
    except ValueError:
        raise MigrationError(f"config version {recorded!r} is not a number") from None
    if not 1 <= version <= CONFIG_VERSION:
        raise MigrationError(f"config version {version}: this thetad reads versions 1 to "
                             f"{CONFIG_VERSION} (a log from a newer thetad?)")
    return version


def migrated(config: dict[str, Any], version: int) -> dict[str, Any]:
    """``config`` (a logged run's resolved keys, of config version ``version``) with every key
    added since that version set to the value that reproduces the run.

    Raises
    ------
    MigrationError
        A key the log's version records is missing.
    """
    out = dict(config)
    for key, (added_in, before) in ADDED.items():
        if key in out:
            continue
        if version >= added_in:
            raise MigrationError(f"its configuration lacks key '{key}', which every log of "
                                 f"config version {added_in} or later records")
        out[key] = before
    return out

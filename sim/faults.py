"""Fault injection from the scenario's ``faults`` list (one table per fault).

Implemented so far:

* ``{kind = "kill", at_cycle = N}``: the process sends itself SIGKILL after cycle N has been
  logged, as a hard crash would (for the crash test of the MCAP log: what was flushed must read
  back).
"""

from __future__ import annotations

import os
import signal
from typing import Any

from fsw.errors import ConfigError

FAULT_KINDS = ("kill",)


class FaultPlan:
    """The faults of a run, checked once per cycle by the harness."""

    def __init__(self, faults: list[dict[str, Any]]) -> None:
        self.kill_at: int | None = None
        for i, fault in enumerate(faults):
            kind = fault.get("kind")
            if kind not in FAULT_KINDS:
                raise ConfigError(f"key 'faults[{i}].kind': {kind!r}, expected one of {list(FAULT_KINDS)}")
            at = fault.get("at_cycle")
            if isinstance(at, bool) or not isinstance(at, int) or at < 0:
                raise ConfigError(f"key 'faults[{i}].at_cycle': {at!r}, expected an integer >= 0")
            unknown = sorted(set(fault) - {"kind", "at_cycle"})
            if unknown:
                raise ConfigError(f"key 'faults[{i}]': unknown entries {unknown}")
            self.kill_at = at

    def after_cycle(self, k: int) -> None:
        """Apply what is due after cycle ``k``."""
        if self.kill_at is not None and k == self.kill_at:
            os.kill(os.getpid(), signal.SIGKILL)

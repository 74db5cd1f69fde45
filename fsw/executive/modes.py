"""Flight modes and the mode logic (run in its own rate group).

=========  ======================================  =============================================
mode       entered when                            the control task
=========  ======================================  =============================================
boot       start                                   holds a zero command until a valid frame
active     first valid frame; frames valid again   runs the control law
safe       ``safe_after_invalid`` consecutive      commands zero (no actuation), law not run
           invalid frames
complete   t ≥ tf (end of the horizon)             holds the last command
=========  ======================================  =============================================

Every change is a :class:`ModeChange` event (telemetry).
"""

from __future__ import annotations

from dataclasses import dataclass

from fsw.errors import ConfigError
from fsw.executive.rules import (MODE_ACTIVE, MODE_BOOT, MODE_COMPLETE, MODE_SAFE, REASON_FIRST_VALID,
                       REASON_HORIZON, REASON_INVALID_STREAK, REASON_VALID_AGAIN, mode_transition)

BOOT, ACTIVE, SAFE, COMPLETE = "boot", "active", "safe", "complete"
#: the modes by code (the codes of :mod:`fsw.executive.rules`)
MODES = tuple(name for _, name in sorted({MODE_BOOT: BOOT, MODE_ACTIVE: ACTIVE, MODE_SAFE: SAFE,
                                          MODE_COMPLETE: COMPLETE}.items()))
#: each mode's code (the compiled tick hands the mode in by it)
CODES = {name: code for code, name in enumerate(MODES)}
#: why a mode changes, by reason code (0: it does not); ``{streak}``: the invalid frames counted
REASONS = tuple(why for _, why in sorted({
    0: "", REASON_HORIZON: "end of horizon", REASON_FIRST_VALID: "first valid frame",
    REASON_INVALID_STREAK: "{streak} consecutive invalid frames",
    REASON_VALID_AGAIN: "valid frames again"}.items()))


@dataclass(frozen=True)
class ModeChange:
    """A mode transition at flight cycle ``cycle`` (time ``t_ns``), with its reason."""

    cycle: int
    t_ns: int
    old: str
    new: str
    reason: str


class ModeManager:
    """Mode logic.

    Parameters
    ----------
    tf_ns : int
        End of the horizon, ns.
    safe_after_invalid : int
        Consecutive invalid frames that send the flight software to SAFE (≥ 1).
    """

    def __init__(self, tf_ns: int, safe_after_invalid: int = 10) -> None:
        if isinstance(safe_after_invalid, bool) or not isinstance(safe_after_invalid, int) \
                or safe_after_invalid < 1:
            raise ConfigError(f"key 'safe_after_invalid': expected an integer >= 1, got "
                              f"{safe_after_invalid!r}")
        self.tf_ns = int(tf_ns)
        self.safe_after_invalid = safe_after_invalid
        self.mode = BOOT
        self.invalid_streak = 0
        self.changes: list[ModeChange] = []

    def observe_frame(self, valid: bool) -> None:
        """Count consecutive invalid frames (called by the executive's readable tick for every
        frame, before its rate groups run; the compiled tick counts them itself)."""
        self.invalid_streak = 0 if valid else self.invalid_streak + 1

    def update(self, cycle: int, t_ns: int, frame_valid: bool) -> str:
        """Evaluate the transitions (:func:`fsw.executive.rules.mode_transition`, the rule the compiled
        tick runs too); returns the (possibly new) mode."""
        new, reason = mode_transition(CODES[self.mode], t_ns, self.tf_ns, frame_valid,
                                      self.invalid_streak, self.safe_after_invalid)
        if reason:
            self.change_to(cycle, t_ns, MODES[new], reason)
        return self.mode

    def change_to(self, cycle: int, t_ns: int, new: str, reason: int) -> None:
        """Enter mode ``new`` at ``cycle`` for the reason numbered ``reason`` (:data:`REASONS`),
        recorded as a :class:`ModeChange`."""
        why = REASONS[reason].format(streak=self.invalid_streak)
        self.changes.append(ModeChange(cycle, int(t_ns), self.mode, new, why))
        self.mode = new

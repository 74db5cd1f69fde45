"""The flight executive's decision rules, each written once.

Every rule here is a plain function of scalars (ints, floats, bools) that returns scalars. The
readable path calls it as it is; the compiled tick (:mod:`fsw.executive.compiled_tick`) calls
the same function compiled by numba (``*_native`` below: ``njit`` of this very source), so the
two paths cannot drift apart. A rule therefore uses only what both Python and numba give the
same meaning: integer ``//`` floors in both, ``round`` of a float is half to even in both
(tests/test_rules.py holds the pairs together on random and edge inputs).

========================  ================================================================
rule                      decides
========================  ================================================================
:func:`frame_code`        what a sensor frame is: usable, invalid or stale
:func:`mode_transition`   the flight mode after a frame (:mod:`fsw.executive.modes`)
:func:`planned_terms`     how many θ-D terms the cycle's budget lets run
                          (:mod:`fsw.executive.budget`)
:func:`grid_position`     the frame's gain-table row and exact grid position
========================  ================================================================

The θ-D law's own rule (the row T0 is carried from, :func:`fsw.laws.rules.t0_origin`) lives
below the laws, in :mod:`fsw.laws.rules`.

Codes: frames :data:`FRAME_USABLE`, :data:`FRAME_INVALID`, :data:`FRAME_STALE`; modes are
indices into :data:`fsw.executive.modes.MODES` (:data:`MODE_BOOT` ...); a mode change's reason
is an index into :data:`fsw.executive.modes.REASONS` (0: the mode stays).
"""

from __future__ import annotations

from numba import njit

#: what :func:`frame_code` returns
FRAME_USABLE, FRAME_INVALID, FRAME_STALE = 0, 1, 2
#: the modes' codes (the order of :data:`fsw.executive.modes.MODES`)
MODE_BOOT, MODE_ACTIVE, MODE_SAFE, MODE_COMPLETE = 0, 1, 2, 3
#: mode-change reasons (indices into :data:`fsw.executive.modes.REASONS`)
REASON_NONE, REASON_HORIZON, REASON_FIRST_VALID, REASON_INVALID_STREAK, REASON_VALID_AGAIN = (
    0, 1, 2, 3, 4)


def frame_code(valid: bool, finite: bool, t_ns: int, last_ns: int, has_last: bool) -> int:
    """What the flight software makes of a frame before the law runs: :data:`FRAME_INVALID`
    when it is flagged invalid (``valid`` false) or a value is not finite (``finite`` false:
    its state, or its schedule value, from which no gain row can be trusted);
    :data:`FRAME_STALE` when its time ``t_ns`` (ns) is not after the last usable frame's
    ``last_ns`` (when ``has_last``: a repeated or reordered frame); else :data:`FRAME_USABLE`."""
    if not valid or not finite:
        return FRAME_INVALID
    if has_last and t_ns <= last_ns:
        return FRAME_STALE
    return FRAME_USABLE


def mode_transition(mode: int, t_ns: int, tf_ns: int, frame_usable: bool, invalid_streak: int,
                    safe_after_invalid: int) -> tuple[int, int]:
    """The mode after a frame at ``t_ns`` (ns): (mode code, reason code; 0 when it stays).
    In order: at or past the horizon ``tf_ns``, complete; from boot, active on a usable frame;
    from active, safe once ``invalid_streak`` reaches ``safe_after_invalid``; from safe,
    active again on a usable frame."""
    if t_ns >= tf_ns:
        new, reason = MODE_COMPLETE, REASON_HORIZON
    elif mode == MODE_BOOT and frame_usable:
        new, reason = MODE_ACTIVE, REASON_FIRST_VALID
    elif mode == MODE_ACTIVE and invalid_streak >= safe_after_invalid:
        new, reason = MODE_SAFE, REASON_INVALID_STREAK
    elif mode == MODE_SAFE and frame_usable:
        new, reason = MODE_ACTIVE, REASON_VALID_AGAIN
    else:
        new, reason = mode, REASON_NONE
    if new == mode:
        return mode, REASON_NONE
    return new, reason


def planned_terms(n_terms: int, budget_ns: int, base_ns: int, per_term_ns: int,
                  inflation: float, anytime: bool) -> int:
    """The θ-D terms a cycle evaluates, of ``n_terms``: all of them unless the overrun policy
    is ``anytime`` (``anytime`` true) with a calibrated per-term cost (``per_term_ns`` > 0);
    then those whose predicted time, ``inflation`` · (``base_ns`` + (terms − 1) ·
    ``per_term_ns``), fits ``budget_ns`` (ns), and always T0 (at least 1)."""
    if per_term_ns <= 0 or not anytime:
        return n_terms
    room = budget_ns - inflation * base_ns
    if room <= 0:
        return 1
    fit = 1 + int(room // (inflation * per_term_ns))
    return fit if fit < n_terms else n_terms


def grid_position(t_ns: int, schedule: float, has_schedule: bool, dt_ns: int, last_row: int,
                  tf_ns: int) -> tuple[int, int]:
    """A frame's gain-table row and exact grid position: (row, position), the row clamped to
    0 … ``last_row``, the position to 0 … ``tf_ns`` (grid units: ns of time, or 10⁻⁹ of the
    schedule variable's unit, e.g. nano-ft of the RLV's downrange).

    The schedule value is the frame's time ``t_ns`` (integer ns), or ``schedule`` (a float,
    the variable's unit) when ``has_schedule``. The row is the nearest one: between rows, the
    row below would use a gain designed for more time-to-go than is left, a lag of up to one
    row (docs/rlv.md measures it). Integer times round half up; a float schedule value rounds
    half to even; a value off the grid is clamped before it is rounded, so every float has a
    row (NaN: row 0; :func:`frame_code` makes such a frame invalid, so no law runs on it)."""
    if has_schedule:
        units = schedule * 1e9
        rows = units / dt_ns
        if not rows >= 0.0:                     # below the grid, or NaN
            k = 0
        elif rows > last_row:
            k = last_row
        else:
            k = round(rows)
        if not units >= 0.0:
            s = 0
        elif units > tf_ns:
            s = tf_ns
        else:
            s = round(units)
        return k, s
    k = (t_ns + dt_ns // 2) // dt_ns
    k = 0 if k < 0 else (last_row if k > last_row else k)
    s = 0 if t_ns < 0 else (tf_ns if t_ns > tf_ns else t_ns)
    return k, s


# The same rules compiled (one source: numba compiles the functions above).
frame_code_native = njit(cache=True)(frame_code)
mode_transition_native = njit(cache=True)(mode_transition)
planned_terms_native = njit(cache=True)(planned_terms)
grid_position_native = njit(cache=True)(grid_position)

"""The θ-D law's decision rule, written once (as :mod:`fsw.executive.rules` writes the
executive's): a plain function of integers that the readable law calls as it is and the compiled
step (:mod:`fsw.laws.thetad_kernel`) calls compiled by numba from this same source."""

from __future__ import annotations

from numba import njit


def t0_origin(s_ns: int, dt_ns: int, last_row: int) -> tuple[int, int]:
    """Where T0 at grid position ``s_ns`` (0 … tf, grid units) is carried from: (row, rest),
    the nearest row (the horizon's row ``last_row`` included) and the distance from it to
    ``s_ns`` in grid units (0: on the row; negative: before it)."""
    row = (s_ns + dt_ns // 2) // dt_ns
    if row > last_row:
        row = last_row
    return row, s_ns - row * dt_ns



t0_origin_native = njit(cache=True)(t0_origin)

"""The flight/truth boundary: what the flight software receives and what it returns.

Small immutable records (NamedTuples: built every cycle, and cheaper to build than frozen
dataclasses), the only things that cross between ``sim`` and ``fsw``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


def all_finite(values: np.ndarray) -> bool:
    """True when every entry of a small 1-D array is finite (no NaN, no ±inf).

    For the few entries of a state or command vector this is cheaper than
    ``np.all(np.isfinite(values))`` (no temporary array), which matters on the per-cycle path.
    """
    return all(map(math.isfinite, values.tolist()))


class SensorFrame(NamedTuple):
    """One measurement delivered to the flight software.

    Attributes
    ----------
    t_ns : int
        Measurement time, integer nanoseconds since the start of the run.
    x : (n,) array
        Measured state, in the plant's state units and frame.
    valid : bool
        False when the sensor flags the frame as bad (dropout); the state is then not used.
    schedule : float or None
        Measured value of the gain-schedule variable, in its units (downrange X in ft for the
        RLV), when the gain table is not scheduled on time; None for time-scheduled plants.
    """

    t_ns: int
    x: np.ndarray
    valid: bool = True
    schedule: float | None = None


class ActuatorCommand(NamedTuple):
    """One command returned by the flight software, held until the next one (zero-order hold).

    Attributes
    ----------
    t_ns : int
        Time the command applies from, integer nanoseconds.
    u : (m,) array
        Command, in the plant's control units.
    cycle : int
        Flight cycle number that produced it.
    """

    t_ns: int
    u: np.ndarray
    cycle: int

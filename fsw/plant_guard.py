"""A user's plant, guarded: its methods get read-only arguments and their own errors.

thetad's built-in plants are its own code. A plant from a user's file is not: a method that
writes into the state it is given would change the truth or the flight software's copy of it
without a word, and with it the run's results; an exception from deep inside it would surface
as a traceback from wherever it was called.
:func:`guard` wraps the methods the flight software and the truth call (:data:`GUARDED`) on the
plant instance:

- every array argument is passed as a read-only view (writing into it raises, and is named);
- any exception is re-raised as :class:`~fsw.errors.PlantError`: one line with the plant, the
  method, the state and the plant's own message (exit code 2 on the command line; a run that
  was going ends with its log marked ``aborted``).

The cost is one Python call and one read-only view per call, paid by user plants only, at
every plant call of a cycle (the van der Pol example makes ~35, most of them the truth's RK4
stages; docs/performance.md).
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from fsw.errors import PlantError
from fsw.interfaces import SensorFrame

#: The plant methods a run calls with states or frames (or without arguments: the split).
GUARDED = ("f", "A", "B", "A0", "g0", "prepare")


def _read_only(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        view = value.view()
        view.setflags(write=False)
        return view
    if isinstance(value, SensorFrame) and isinstance(value.x, np.ndarray):
        return value._replace(x=_read_only(value.x))
    return value


def _shown(value: Any) -> str:
    if isinstance(value, SensorFrame):
        value = value.x
    if isinstance(value, np.ndarray):
        return np.array2string(value, precision=6, separator=", ", threshold=12)
    return repr(value)


def guard(plant: Any) -> Any:
    """``plant`` with :data:`GUARDED` methods wrapped on the instance (module docstring); a
    plant already guarded is returned as it is."""
    if getattr(plant, "_guarded", False):
        return plant
    for name in GUARDED:
        method = getattr(plant, name, None)
        if method is None or not callable(method):
            continue
        setattr(plant, name, _wrapped(plant, name, method))
    plant._guarded = True
    return plant


def _failure(plant: Any, name: str, args: tuple, exc: Exception) -> PlantError:
    at = f"x={_shown(args[0])}" if args else ""
    text = str(exc).splitlines()[0] if str(exc) else ""
    hint = (" (a plant method must not write into its argument: copy it first)"
            if "read-only" in text else "")
    return PlantError(f"plant '{plant.name}': {name}({at}) raised {type(exc).__name__}: "
                      f"{text}{hint}")


def _wrapped(plant: Any, name: str, method):
    ndarray = np.ndarray

    @functools.wraps(method)
    def call(*args):
        try:
            if len(args) == 1 and type(args[0]) is ndarray:     # the state: the common call
                view = args[0].view()
                view.setflags(write=False)          # (the cheapest way)
                return method(view)
            return method(*[_read_only(a) for a in args])
        except PlantError:
            raise
        except Exception as exc:                      # the plant's own failure, named
            raise _failure(plant, name, args, exc) from None
    return call

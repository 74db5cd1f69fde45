"""The registry of control laws: the one place that maps a ``controller`` name to its class.

Every law implements :class:`fsw.laws.base.ControlLaw` and is built as
``Law(plant, table, settings)``. Adding a law is one module under ``fsw/laws/`` and one line in
:data:`LAWS` (classes are named as ``module:Class`` and imported on first use, so listing the
names, as the command line does, costs nothing).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from fsw.errors import ConfigError

if TYPE_CHECKING:                       # the names only: listing the laws imports no law
    from fsw.gains.table import GainTable
    from fsw.laws.base import ControlLaw
    from fsw.laws.thetad import ThetaDSettings
    from fsw.plant import Plant

#: controller name -> "module:Class" of the law.
LAWS: dict[str, str] = {
    "thetad": "fsw.laws.thetad:ThetaDLaw",     # the finite-time θ-D series (seed section 2)
    "fsdre": "fsw.laws.fsdre:FsdreLaw",        # the finite-horizon SDRE baseline
}

#: the same controllers over a discrete gain table (``form = "discrete"``, docs/method.md).
DISCRETE_LAWS: dict[str, str] = {
    "thetad": "fsw.laws.thetad_discrete:DiscreteThetaDLaw",
    "fsdre": "fsw.laws.fsdre_discrete:DiscreteFsdreLaw",
}

CONTROLLERS = tuple(LAWS)


def make_law(controller: str, plant: Plant, table: GainTable, settings: ThetaDSettings) -> ControlLaw:
    """The law named ``controller`` over ``table`` (its discrete form for a discrete table:
    the table records which form it holds).

    Raises
    ------
    ConfigError
        For an unknown controller name or bad θ-D settings.
    """
    if controller not in LAWS:
        raise ConfigError(f"key 'controller': {controller!r}, expected one of {list(CONTROLLERS)}")
    registry = DISCRETE_LAWS if getattr(table, "form", "continuous") == "discrete" else LAWS
    module, _, name = registry[controller].partition(":")
    return getattr(importlib.import_module(module), name)(plant, table, settings)

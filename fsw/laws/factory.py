"""Build a control law by name: the one switch between θ-D and FSDRE."""

from __future__ import annotations

from fsw.errors import ConfigError
from fsw.gains.table import GainTable
from fsw.laws.base import ControlLaw
from fsw.laws.fsdre import FsdreLaw
from fsw.laws.thetad import ThetaDLaw, ThetaDSettings
from fsw.plant import Plant

CONTROLLERS = ("thetad", "fsdre")


def make_law(controller: str, plant: Plant, table: GainTable, settings: ThetaDSettings) -> ControlLaw:
    """The law named ``controller`` ("thetad" or "fsdre") over ``table``.

    Raises
    ------
    ConfigError
        For an unknown controller name or bad θ-D settings.
    """
    if controller == "thetad":
        return ThetaDLaw(plant, table, settings)
    if controller == "fsdre":
        return FsdreLaw(plant, table)
    raise ConfigError(f"key 'controller': {controller!r}, expected one of {list(CONTROLLERS)}")

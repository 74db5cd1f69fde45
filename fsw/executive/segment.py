"""The flight segment: all the flight software of a run behind one port.

A segment takes one cycle's sensor frames (by vehicle name) and returns the commands of the
vehicles it controls. Every controlled vehicle runs its own :class:`~fsw.executive.flight_executive.FlightExecutive`
(modes, rate groups, budget); the engine, a link or ``thetad verify`` only ever call
:meth:`FlightSegment.step`. Single-vehicle runs name their one vehicle ``None`` (their logs carry
no ``vehicle`` field).
"""

from __future__ import annotations

from typing import Mapping, Protocol

from fsw.executive.flight_executive import FlightExecutive
from fsw.interfaces import ActuatorCommand, SensorFrame

Vehicle = str | None


class FlightSegment(Protocol):
    """What every run's flight side offers."""

    #: Vehicles whose frames :meth:`step` takes, in order (controlled or not).
    observed: tuple[Vehicle, ...]
    #: Vehicles it commands, in order; each has an executive.
    controlled: tuple[Vehicle, ...]
    executives: dict[Vehicle, FlightExecutive]

    def step(self, frames: Mapping[Vehicle, SensorFrame]) -> dict[Vehicle, ActuatorCommand]:
        """One cycle: the frames of :attr:`observed` in, the commands of :attr:`controlled` out."""
        ...


class SingleVehicle:
    """One vehicle's flight software (the plant scenarios)."""

    observed = (None,)
    controlled = (None,)

    def __init__(self, executive: FlightExecutive) -> None:
        self.executive = executive
        self.executives = {None: executive}

    def step(self, frames: Mapping[Vehicle, SensorFrame]) -> dict[Vehicle, ActuatorCommand]:
        return {None: self.executive.tick(frames[None])}


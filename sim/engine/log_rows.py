"""The engine's cycles as log rows, built from the engine's thread after the flight step:
nothing here is inside the measured control step.

A row is a plain tuple in :class:`telemetry.cycle_rows.CycleRow`'s field order (what the logs
take, and what crosses the pipe to the log-writer process): building the named tuple itself
cost 1.4 µs a row more (4.8 against 3.4 µs, the 2-D benchmark's rows measured alone), a fifth of
the log's cost in the loop.
"""

from __future__ import annotations

from fsw.flight_software import CycleRecord
from fsw.interfaces import ActuatorCommand, SensorFrame
from sim.engine.loop import VehicleCycle


def cycle_row(k: int, t_ns: int, c: VehicleCycle) -> tuple:
    """One vehicle's cycle as the engine saw it: truth, frame and (when controlled) the flight
    software's command, terms and timing, the input the truth integrated and the running cost."""
    frame = c.frame
    if c.command is None:
        return (c.name, k, t_ns, c.truth_state.tolist(), bool(frame.valid), frame.x.tolist(),
                frame.schedule, None, None, 0, 0, 0, "", [], [], 0, "", None, None)
    truth = c.truth
    return _controlled_row(c.name, k, t_ns, c.truth_state.tolist(), frame, c.command,
                           c.u_applied.tolist(), c.record, truth.state_cost, truth.control_cost)


def flight_row(frame: SensorFrame, command: ActuatorCommand, record: CycleRecord) -> tuple:
    """What a flight process alone (``hil-fsw``) saw and did: the frame, command, terms and
    timing (no truth, no applied input, no cost)."""
    return _controlled_row(None, record.cycle, frame.t_ns, None, frame, command, None, record,
                           None, None)


def _controlled_row(vehicle, k: int, t_ns: int, truth: list | None, frame: SensorFrame,
                    command: ActuatorCommand, u_applied: list | None, record: CycleRecord,
                    state_cost: float | None, control_cost: float | None) -> tuple:
    """The row of a commanded vehicle: the frame and the flight software's command, terms and
    timing from its record, with what the caller knows of the truth."""
    step = record.step
    return (vehicle, k, t_ns, truth, bool(frame.valid), frame.x.tolist(), frame.schedule,
            command.u.tolist(), u_applied, record.gain_cycle, step.terms_used,
            record.terms_planned, step.guard, step.contributions.tolist(),
            step.term_norms.tolist(), record.step_ns, record.event, state_cost, control_cost)

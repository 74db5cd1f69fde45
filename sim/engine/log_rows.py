"""The engine's cycles as log rows (:class:`telemetry.cycle_rows.CycleRow`), built from the
engine's thread after the flight step: nothing here is inside the measured control step."""

from __future__ import annotations

from fsw.flight_software import CycleRecord
from fsw.interfaces import ActuatorCommand, SensorFrame
from sim.engine.loop import VehicleCycle
from telemetry.cycle_rows import CycleRow


def cycle_row(k: int, t_ns: int, c: VehicleCycle) -> CycleRow:
    """One vehicle's cycle as the engine saw it: truth, frame and (when controlled) the flight
    software's command, terms and timing, the input the truth integrated and the running cost."""
    frame = c.frame
    if c.command is None:
        return CycleRow(c.name, k, t_ns, c.truth_state.tolist(), bool(frame.valid),
                        frame.x.tolist(), frame.schedule, None, None, 0, 0, 0, "", [], [], 0, "",
                        None, None)
    step = c.record.step
    return CycleRow(c.name, k, t_ns, c.truth_state.tolist(), bool(frame.valid), frame.x.tolist(),
                    frame.schedule, c.command.u.tolist(), c.u_applied.tolist(),
                    c.record.gain_cycle, step.terms_used, c.record.terms_planned, step.guard,
                    step.contributions.tolist(), step.term_norms.tolist(), c.record.step_ns,
                    c.record.event, c.truth.state_cost, c.truth.control_cost)


def flight_row(frame: SensorFrame, command: ActuatorCommand, record: CycleRecord) -> CycleRow:
    """What a flight process alone (``hil-fsw``) saw and did: the frame, command, terms and
    timing (no truth, no applied input, no cost)."""
    step = record.step
    return CycleRow(None, record.cycle, frame.t_ns, None, bool(frame.valid), frame.x.tolist(),
                    frame.schedule, command.u.tolist(), None, record.gain_cycle, step.terms_used,
                    record.terms_planned, step.guard, step.contributions.tolist(),
                    step.term_norms.tolist(), record.step_ns, record.event, None, None)

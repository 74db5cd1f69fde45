"""Publishes a run's per-cycle data to a telemetry sink (MCAP), from the engine's thread, after the
flight step: nothing here is inside the measured control step."""

from __future__ import annotations

import numpy as np

from fsw.flight_software import CycleRecord
from fsw.interfaces import ActuatorCommand, SensorFrame
from telemetry import messages as msg
from telemetry.mcap_sink import McapSink


class CyclePublisher:
    """Turns one cycle's objects into telemetry messages on ``sink``."""

    def __init__(self, sink: McapSink, state_names: tuple[str, ...], truth_names: tuple[str, ...],
                 measurement_names: tuple[str, ...], control_names: tuple[str, ...],
                 truth_frame: str, budget_ns: int, vehicle: str | None = None) -> None:
        self.sink = sink
        self._vehicle = vehicle
        self._state_names = state_names
        self._truth_names = truth_names
        self._meas_names = measurement_names
        self._u_names = control_names
        self._truth_frame = truth_frame
        self._budget_ns = budget_ns
        # orbit scenarios: every body's ECI position as standard Foxglove messages (/tf, /poses)
        self._bodies = {name[:-3]: i for i, name in enumerate(truth_names) if name.endswith("_rx")}
        if self._bodies:
            sink.register_bodies(tuple(self._bodies))

    def cycle(self, k: int, t_ns: int, truth_state: np.ndarray, frame: SensorFrame,
              command: ActuatorCommand, u_applied: np.ndarray, record: CycleRecord,
              state_cost: float, control_cost: float) -> None:
        """Publish the truth state, the sensor frame, the command, the terms, timing and cost."""
        self.observed(k, t_ns, truth_state, frame)
        self.flight(k, t_ns, command, record, u_applied)
        self._publish(msg.COST, k, t_ns, {"state": state_cost, "control": control_cost})
        if self._bodies:
            self._poses(t_ns, truth_state)

    def flight(self, k: int, t_ns: int, command: ActuatorCommand, record: CycleRecord,
               u_applied: np.ndarray | None = None) -> None:
        """Publish what the flight software did: the command (and what the actuator applied,
        when known), the terms and the timing. A flight process alone (``hil-fsw``) publishes
        this and the sensor frame (:meth:`sensed`)."""
        pub = self._publish
        cmd = {"u": dict(zip(self._u_names, command.u.tolist()))}
        if u_applied is not None:
            cmd["u_applied"] = dict(zip(self._u_names, u_applied.tolist()))
        pub(msg.COMMAND, k, t_ns, cmd)
        step = record.step
        pub(msg.THETAD_TERMS, k, t_ns, {"gain_cycle": record.gain_cycle,
                                        "terms_used": step.terms_used,
                                        "terms_planned": record.terms_planned,
                                        "guard": step.guard,
                                        "contributions": step.contributions.tolist(),
                                        "term_norms": step.term_norms.tolist()})
        pub(msg.TIMING, k, t_ns, {"step_ns": record.step_ns, "budget_ns": self._budget_ns,
                                  "event": record.event})

    def _publish(self, mtype: msg.MessageType, k: int, t_ns: int, payload: dict) -> None:
        self.sink.publish(mtype, k, t_ns, payload, self._vehicle)

    def observed(self, k: int, t_ns: int, truth_state: np.ndarray, frame: SensorFrame) -> None:
        """Publish the truth state and the sensor frame only (an uncontrolled vehicle)."""
        self._publish(msg.TRUTH_STATE, k, t_ns, {
            "frame": self._truth_frame, "state": dict(zip(self._truth_names, truth_state.tolist()))})
        self.sensed(k, t_ns, frame)

    def sensed(self, k: int, t_ns: int, frame: SensorFrame) -> None:
        """Publish the sensor frame the flight software saw."""
        sensed = {"valid": bool(frame.valid), "x": dict(zip(self._meas_names, frame.x.tolist()))}
        if frame.schedule is not None:      # absent for time-scheduled plants (keeps the fast path)
            sensed["schedule"] = frame.schedule
        self._publish(msg.SENSOR_FRAME, k, t_ns, sensed)

    def _poses(self, t_ns: int, truth_state: np.ndarray) -> None:
        state = truth_state.tolist()
        self.sink.publish_bodies(t_ns, {body: state[i:i + 3] for body, i in self._bodies.items()})

    def event(self, cycle: int, t_ns: int, kind: str, detail: str) -> None:
        """Publish one event (slip, degradation, mode change)."""
        self._publish(msg.EVENT, cycle, t_ns, {"kind": kind, "detail": detail})

    def outcome(self, cycle: int, t_ns: int, summary: dict) -> None:
        """Publish the run's summary and outcomes (once, at the end)."""
        self._publish(msg.OUTCOME, cycle, t_ns, {"summary": summary})

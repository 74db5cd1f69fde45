"""Telemetry message types: one JSON schema per type, versioned, and their MCAP topics.

Every message is a JSON object (``json`` message encoding, ``jsonschema`` schema encoding): the
numeric fields are objects keyed by name (``u.u1``, ``state.v``) so that Foxglove's Plot panel
plots them by path (``/fsw/command.u.u1``). Units are in each schema's field descriptions.
Non-finite floats are written as ``null`` and their paths listed in ``_nonfinite``.

Log time of every message = the log's epoch + the exact integer simulation time in ns; the cycle
is each message's ``cycle`` field (the MCAP sequence counts a channel's messages).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

SCHEMA_VERSION = 1


@dataclass(frozen=True)
class MessageType:
    """A telemetry message type: its schema name, MCAP topic and JSON schema."""

    name: str
    topic: str
    description: str
    properties: dict

    def schema_json(self) -> bytes:
        """The JSON schema (draft 2020-12) as bytes."""
        return json.dumps({
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": self.name,
            "description": f"{self.description} (thetad schema version {SCHEMA_VERSION})",
            "type": "object",
            "properties": {
                "cycle": {"type": "integer", "description": "flight cycle number"},
                "t_ns": {"type": "integer", "description": "simulation time, ns"},
                "vehicle": {"type": "string",
                            "description": "which vehicle (multi-vehicle runs only: consensus)"},
                "_nonfinite": {"type": "array", "items": {"type": "string"},
                               "description": "paths of fields that were NaN or inf (written null)"},
                **self.properties,
            },
        }, sort_keys=True).encode()


def _named(description: str) -> dict:
    return {"type": "object", "additionalProperties": {"type": ["number", "null"]},
            "description": description}


TRUTH_STATE = MessageType("thetad.TruthState", "/truth/state",
                          "truth state of every body in its own frame (ECI for orbits)",
                          {"frame": {"type": "string"},
                           "state": _named("truth state by name; units in the run metadata")})
SENSOR_FRAME = MessageType("thetad.SensorFrame", "/fsw/sensor",
                           "the sensor frame the flight software saw",
                           {"valid": {"type": "boolean"},
                            "x": _named("measured vector by name, measurement units"),
                            "schedule": {"type": ["number", "null"],
                                         "description": "gain-schedule value (RLV: downrange, ft); "
                                                        "absent for time-scheduled plants"}})
COMMAND = MessageType("thetad.Command", "/fsw/command", "actuator command issued and applied",
                      {"u": _named("command as issued, control units"),
                       "u_applied": _named("input the truth integrated (after the actuator model)")})
THETAD_TERMS = MessageType("thetad.ThetaDTerms", "/fsw/terms",
                           "each series term's share of the command and the gain-table row used",
                           {"gain_cycle": {"type": "integer"},
                            "terms_used": {"type": "integer"},
                            "terms_planned": {"type": "integer"},
                            "guard": {"type": "string"},
                            "contributions": {"type": "array", "description": "rows: T0, T1, …; control units"},
                            "term_norms": {"type": "array"}})
COST = MessageType("thetad.Cost", "/sim/cost", "running cost integrals so far",
                   {"state": {"type": "number"}, "control": {"type": "number"}})
TIMING = MessageType("thetad.Timing", "/fsw/timing", "control-step time and budget counters",
                     {"step_ns": {"type": "integer"}, "budget_ns": {"type": "integer"},
                      "event": {"type": "string"}})
ESTIMATE = MessageType("thetad.Estimate", "/fsw/estimate",
                       "the estimator's estimate after this frame (the law flew on it)",
                       {"x": _named("the estimate x̂ by state name, state units"),
                        "sigma": _named("√diag P by state name (one standard deviation)"),
                        "P": {"type": "array", "description": "the covariance P, rows"},
                        "innovation": _named("y − H x̂⁻ by measured name (null: not used)"),
                        "updated": {"type": "boolean",
                                    "description": "false: predicted through the frame"}})
EVENT = MessageType("thetad.Event", "/fsw/events", "slips, degradations, mode changes",
                    {"kind": {"type": "string"}, "detail": {"type": "string"}})
OUTCOME = MessageType("thetad.Outcome", "/sim/outcome", "scenario outcomes and the run summary",
                      {"summary": {"type": "object"}})

ALL_TYPES = (TRUTH_STATE, SENSOR_FRAME, COMMAND, THETAD_TERMS, COST, TIMING, ESTIMATE, EVENT,
             OUTCOME)

"""Outcome kinds: what a run's summary holds about its scenario's goal, and when it is met.

Each truth model names its kind (``OUTCOME`` on the class); a formation run's kind is
``docking``. A summary carries it as ``outcome_kind``, and generic code (text summaries, sweeps,
campaigns, fault campaigns) asks :data:`OUTCOMES` about it, never the summary's keys.

| kind | held in | accepted when |
|---|---|---|
| ``touchdown`` (RLV) | ``touchdown`` | touchdown ok (|h| ≤ 1 ft, |γ| < 1°, sink < 9 ft/s at X_f) |
| ``tracking`` (J2 formation) | ``tracking`` | tracking position error at tf ≤ 1 cm |
| ``docking`` (consensus) | ``docking`` | every follower's docking position error ≤ 2e-3 length units |
| ``final_state`` (others) | ``final_state_norm`` | final ‖x‖ ≤ 0.1 |

Adding a kind: a class here with the five methods of :class:`FinalState` and a line in
:data:`OUTCOMES`; the truth model sets ``OUTCOME`` to its name.
"""

from __future__ import annotations

from typing import Any

TRACKING_MAX_M = 0.01
DOCKING_MAX = 2e-3
FINAL_NORM_MAX = 0.1


class FinalState:
    """Regulation to the origin: the final state's norm."""

    def figures(self, s: dict[str, Any]) -> dict[str, float]:
        """Flat numbers for campaign tables (besides ``cost`` and ``u_max``)."""
        return {"final_norm": s["final_state_norm"]}

    def accepted(self, s: dict[str, Any]) -> bool:
        return s["final_state_norm"] <= FINAL_NORM_MAX

    def note(self, s: dict[str, Any]) -> str:
        """One line for tables (fault campaign)."""
        return f"‖x(tf)‖ = {s['final_state_norm']:.3g}"

    def text_row(self, s: dict[str, Any]) -> tuple[str, str] | None:
        """A row of the human summary, or None (the final state has its own row)."""
        return None

    def columns(self, s: dict[str, Any]) -> dict[str, Any]:
        """Sweep table columns."""
        return {"final_norm": s["final_state_norm"]}


class Touchdown(FinalState):
    """RLV landing: altitude, flight-path angle and sink rate at X_f."""

    def figures(self, s):
        td = s["touchdown"]
        return {"sink_ftps": td["sink_rate_ftps"], "h_ft": td["h_ft"], "gamma_deg": td["gamma_deg"]}

    def accepted(self, s):
        return bool(s["touchdown"]["ok"])

    def note(self, s):
        td = s["touchdown"]
        return (f"h {td['h_ft']:.3g} ft, γ {td['gamma_deg']:.3g}°, sink {td['sink_rate_ftps']:.3g} "
                f"ft/s" + (" (left the envelope)" if td["envelope_exit"] else ""))

    def text_row(self, s):
        td = s["touchdown"]
        return ("touchdown", f"{'OK' if td['ok'] else 'NOT OK'}: h {td['h_ft']:.3g} ft, "
                             f"gamma {td['gamma_deg']:.3g} deg, sink {td['sink_rate_ftps']:.3g} "
                             f"ft/s at X = {td['downrange_ft']:.6g} ft, t = {td['time_s']:.2f} s")

    def columns(self, s):
        td = s["touchdown"]
        return {"h_ft": td["h_ft"], "gamma_deg": td["gamma_deg"],
                "sink_ftps": td["sink_rate_ftps"], "ok": td["ok"]}


class Tracking(FinalState):
    """J2 formation: the deputy's position error against the PCO at tf."""

    def figures(self, s):
        return {"tracking_mm": s["tracking"]["position_error_m"] * 1e3}

    def accepted(self, s):
        return s["tracking"]["position_error_m"] <= TRACKING_MAX_M

    def note(self, s):
        return f"tracking error {self.figures(s)['tracking_mm']:.3g} mm"

    def text_row(self, s):
        tr = s["tracking"]
        return ("tracking", f"position error {tr['position_error_m'] * 1e3:.3g} mm, velocity "
                            f"error {tr['velocity_error_mps']:.3g} m/s at t = {tr['t_s']:g} s")


class Docking(FinalState):
    """Consensus: every follower's position error to the leader at tf."""

    def figures(self, s):
        return {"docking_max": max(s["docking"]["position_error"])}

    def accepted(self, s):
        return max(s["docking"]["position_error"]) <= DOCKING_MAX

    def note(self, s):
        return "docking errors " + ", ".join(f"{e:.2g}" for e in s["docking"]["position_error"])

    def columns(self, s):
        return self.figures(s)


#: Outcome kinds by name (a summary's ``outcome_kind``).
OUTCOMES: dict[str, FinalState] = {"final_state": FinalState(), "touchdown": Touchdown(),
                                   "tracking": Tracking(), "docking": Docking()}


def outcome_of(summary: dict[str, Any]) -> FinalState:
    """The outcome kind of a summary (``final_state`` when it names none)."""
    return OUTCOMES[summary.get("outcome_kind", "final_state")]

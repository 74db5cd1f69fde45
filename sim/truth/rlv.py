"""RLV approach-and-landing truth, in time (seed 3.1, eqs. 3.1–3.8).

Point mass in a vertical plane over a flat Earth, exponential atmosphere ρ = ρ0 e^{−h/H}, lift
C_L = C_L0 α, drag C_D = C_D0 + K C_L², α driven by the α-rate command u (rad/s):

    v̇ = −ρ v² (S/m) C_D / 2 − g sin γ        ḣ = v sin γ
    γ̇ =  ρ v (S/m) C_L / 2 − g cos γ / v      Ẋ = v cos γ        α̇ = u

Truth state [v ft/s, γ rad, h ft, X ft, α rad]; time t (s) is kept exactly in integer ns.
Integrated by RK4 at ``substeps`` steps per flight cycle. The run ends when X reaches X_f: the
crossing is located inside the RK4 step by linear interpolation of the step's end points (the
step is ~0.3 ft at 1 kHz, so the interpolation error is far below the touchdown figures), and the
touchdown state is that interpolated state.

The flight software measures the flight-model state [v, γ, h, t, α] (or [v, γ, h, α]) and the
downrange X, its gain-schedule variable. The cost J of the seed (eq. 3.14) is over downrange:
its running part is integrated here as ½(xᵀQx + uᵀRu)·(dX/dt) dt.

Touchdown requirement (seed, after James 1988): h ≈ 0 at X_f (|h| ≤ ``h_tol_ft``, default 1 ft),
|γ| < 1°, sink rate |v sin γ| < 9 ft/s. Leaving the envelope (v ≤ 0, |γ| ≥ 90°, or the ground:
h below −h_tol_ft before X_f) ends the run
with ``touchdown.ok = false`` and ``envelope_exit`` set.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fsw.errors import ConfigError
from fsw.plant import Plant
from sim.truth import plant_native, rlv_native
from sim.truth.integrators import half_quadratic, rk4_step

TRUTH_STATE_NAMES = ("v", "gamma", "h", "X", "alpha")
TRUTH_STATE_UNITS = ("ft/s", "rad", "ft", "ft", "rad")
RLV_TRUTH_KEYS = ("X0", "h_tol_ft", "gamma_tol_deg", "sink_max_ftps")
#: the integrated vector [v, γ, h, X, α, t, ½∫xᵀQx, ½∫uᵀRu]'s entries of the state and the costs
_STATE_AND_COSTS = np.array([0, 1, 2, 3, 4, 6, 7])


class RlvTruth:
    """Time-domain RLV truth driving a downrange-scheduled flight model.

    Parameters
    ----------
    plant : Plant
        The flight model (RlvDownrange or RlvDownrange4): its parameters (ρ0, H, C_L0, C_D0, K,
        S/m, g) are the truth's too, and its state layout defines the measurement.
    x0_flight : (n,) array
        Initial flight-model state ([v, γ, h, t, α] or [v, γ, h, α]).
    x_final_ft : float
        X_f, the downrange of touchdown.
    substeps : int
        RK4 steps per flight cycle.
    q, r : arrays
        Weights of the running cost (flight-model state).
    X0 : float
        Initial downrange, ft.
    """

    #: Outcome kind of its runs (:mod:`sim.truth.outcomes`).
    OUTCOME = "touchdown"

    frame = "vertical plane, flat Earth"
    state_names = TRUTH_STATE_NAMES
    state_units = TRUTH_STATE_UNITS

    def __init__(self, plant: Plant, x0_flight: np.ndarray, x_final_ft: float, substeps: int,
                 q: np.ndarray, r: np.ndarray, X0: float = 0.0, h_tol_ft: float = 1.0,
                 gamma_tol_deg: float = 1.0, sink_max_ftps: float = 9.0,
                 kernel: str = "numpy") -> None:
        self.p = dict(plant.p)
        #: "numba": the compiled cycle (sim/truth/rlv_native.py); "numpy": the readable one.
        self.path = "numba" if kernel == "numba" else "numpy"
        self._p_native = np.array([self.p[k] for k in ("rho0", "H", "CL0", "CD0", "K",
                                                        "S_over_m", "g")], dtype=float)
        self.n_flight = plant.n
        self.has_t = plant.n == 5
        x0 = np.asarray(x0_flight, dtype=float)
        if not 0.0 <= X0 < x_final_ft:
            raise ConfigError(f"key 'truth_params.X0': {X0} ft, expected 0 <= X0 < X_f = {x_final_ft}")
        # augmented state: v, γ, h, X, α, t, ∫½xᵀQx dX, ∫½uᵀRu dX
        self.t0_s = float(x0[3]) if self.has_t else 0.0
        self._y = np.array([x0[0], x0[1], x0[2], X0, x0[-1], self.t0_s, 0.0, 0.0])
        self.t_ns = 0
        self.x_final_ft = float(x_final_ft)
        self.substeps = int(substeps)
        self._q, self._r = q, r
        self.tol = {"h_ft": h_tol_ft, "gamma_deg": gamma_tol_deg, "sink_ftps": sink_max_ftps}
        self.done = False
        self.envelope_exit = ""
        self.h_min_ft = float(x0[2])
        self._touchdown_y: np.ndarray | None = None
        if self.path == "numba":
            self._warm_compiled()

    def _warm_compiled(self) -> None:
        """Run the compiled cycle once on a scratch copy of the state (zero input, zero step):
        numba loads a compiled function from its cache at its first call, which is paid here,
        at construction, and not inside the first flight cycle."""
        half_uru = plant_native.half_quadratic(np.zeros(self._r.shape[0]), self._r)
        rlv_native.rlv_cycle(self._y.copy(), 0.0, half_uru, self._p_native, self._q, self.has_t,
                             0.0, 1, self.x_final_ft, self.tol["h_ft"], self.h_min_ft)

    @classmethod
    def from_scenario(cls, plant: Plant, x0: np.ndarray, tf: float, substeps: int, q: np.ndarray,
                      r: np.ndarray, params: dict[str, Any], kernel: str = "numba"
                      ) -> "RlvTruth":
        """Build from a scenario (``truth_params`` keys :data:`RLV_TRUTH_KEYS`)."""
        unknown = sorted(set(params) - set(RLV_TRUTH_KEYS))
        if unknown:
            raise ConfigError(f"key 'truth_params': unknown entries {unknown} for the RLV truth; "
                              f"known: {list(RLV_TRUTH_KEYS)}")
        needed = ("rho0", "H", "CL0", "CD0", "K", "S_over_m", "g")
        if any(k not in plant.p for k in needed) or plant.n not in (4, 5):
            raise ConfigError(f"key 'truth': \"rlv\" flies the RLV's point-mass aerodynamics and "
                              f"needs an RLV plant (4 or 5 states, parameters {list(needed)}); "
                              f"plant '{plant.name}' is not one (truth = \"plant\" flies its "
                              f"own f(x))")
        return cls(plant, x0, tf, substeps, q, r, **{k: float(v) for k, v in params.items()},
                   kernel=kernel)

    # --- truth dynamics ----------------------------------------------------------------
    def _flight_state(self, y: np.ndarray) -> np.ndarray:
        if self.has_t:
            return np.array([y[0], y[1], y[2], y[5], y[4]])
        return np.array([y[0], y[1], y[2], y[4]])

    def _deriv(self, y: np.ndarray, u: float, half_uru: float) -> np.ndarray:
        p = self.p
        v, gamma, h, alpha = y[0], y[1], y[2], y[4]
        rho = p["rho0"] * math.exp(-h / p["H"])
        cl = p["CL0"] * alpha
        cd = p["CD0"] + p["K"] * cl * cl
        qa = 0.5 * rho * v * p["S_over_m"]
        sg, cg = math.sin(gamma), math.cos(gamma)
        x_dot = v * cg
        xf = self._flight_state(y)
        return np.array([
            -qa * v * cd - p["g"] * sg,
            qa * cl - p["g"] * cg / v,
            v * sg,
            x_dot,
            u,
            1.0,
            0.5 * float(xf @ self._q @ xf) * x_dot,
            half_uru * x_dot,
        ])

    # --- the truth interface -----------------------------------------------------------
    @property
    def state(self) -> np.ndarray:
        """Truth state [v, γ, h, X, α] (copy)."""
        return self._y[:5].copy()

    @property
    def state_and_costs(self) -> np.ndarray:
        """:attr:`state`, then the two running costs so far (one new array: what the loop's
        track keeps a cycle; the integration's time, between them in the integrated vector,
        left out)."""
        return self._y[_STATE_AND_COSTS]

    @property
    def goal_limits(self) -> dict:
        """The touchdown requirement for displays: the downrange where it applies (ft) and the
        bands of the states it bounds there (h in ft, γ in rad)."""
        gamma = float(np.radians(self.tol["gamma_deg"]))
        return {"at": {"X": self.x_final_ft},
                "bands": {"h": [-self.tol["h_ft"], self.tol["h_ft"]], "gamma": [-gamma, gamma]}}

    def measurement(self) -> tuple[np.ndarray, float | None]:
        """(flight-model state, downrange X in ft)."""
        return self._flight_state(self._y), float(self._y[3])

    @property
    def state_cost(self) -> float:
        return float(self._y[6])

    @property
    def control_cost(self) -> float:
        return float(self._y[7])

    def terminal_state(self) -> np.ndarray:
        """Flight-model state at touchdown (X = X_f), or the current one if not reached."""
        return self._flight_state(self._y)

    def perturb(self, dx: np.ndarray) -> None:
        """Add ``dx`` (flight-model state units) to v, γ, h and α: a process-noise kick
        (:mod:`sim.environment.process_noise`; a flight model holding t: its time entry takes
        none, time is the clock's)."""
        y = self._y
        y[0] += dx[0]
        y[1] += dx[1]
        y[2] += dx[2]
        y[4] += dx[-1]

    def propagate(self, u: np.ndarray, dt_ns: int) -> None:
        """Advance one flight cycle with α̇ = u held; stop at X_f or on leaving the envelope."""
        if self.done:
            return
        u0 = float(u[0])
        u = np.asarray(u, dtype=float)
        half_uru = (plant_native.half_quadratic(u, self._r) if self.path == "numba"
                    else half_quadratic(u, self._r))
        h_s = dt_ns * 1e-9 / self.substeps
        y = self._y
        if self.path == "numba":
            self._propagate_native(u0, half_uru, h_s)
            self.t_ns += dt_ns
            return

        def deriv(yy: np.ndarray) -> np.ndarray:
            return self._deriv(yy, u0, half_uru)

        for _ in range(self.substeps):
            y_new = rk4_step(deriv, y, h_s)
            if y_new[3] >= self.x_final_ft:
                s = (self.x_final_ft - y[3]) / (y_new[3] - y[3])
                self._touchdown_y = y + s * (y_new - y)
                self._touchdown_y[3] = self.x_final_ft
                self._y = self._touchdown_y.copy()
                self.done = True
                break
            y = y_new
            self.h_min_ft = min(self.h_min_ft, float(y[2]))
            if not (y[0] > 0.0 and abs(y[1]) < 0.5 * math.pi and y[2] > -self.tol["h_ft"]
                    and np.all(np.isfinite(y))):
                self.envelope_exit = (f"left the envelope at t = {y[5]:.3f} s: v = {y[0]:.4g} ft/s, "
                                      f"gamma = {math.degrees(y[1]):.4g} deg, h = {y[2]:.4g} ft "
                                      f"at X = {y[3]:.6g} ft")
                self._y = y
                self.done = True
                break
        else:
            self._y = y
        self.t_ns += dt_ns

    def _propagate_native(self, u0: float, half_uru: float, h_s: float) -> None:
        y = self._y                                  # advanced in place
        status, self.h_min_ft = rlv_native.rlv_cycle(
            y, u0, half_uru, self._p_native, self._q, self.has_t, h_s, self.substeps,
            self.x_final_ft, self.tol["h_ft"], self.h_min_ft)
        if status == rlv_native.TOUCHDOWN:
            self._touchdown_y = y.copy()
            self.done = True
        elif status == rlv_native.ENVELOPE_EXIT:
            self.envelope_exit = (f"left the envelope at t = {y[5]:.3f} s: v = {y[0]:.4g} ft/s, "
                                  f"gamma = {math.degrees(y[1]):.4g} deg, h = {y[2]:.4g} ft "
                                  f"at X = {y[3]:.6g} ft")
            self.done = True

    def outcome(self) -> dict[str, Any]:
        """``touchdown``: h_ft, gamma_deg, sink_rate_ftps, downrange_ft, ok (+ time, v, α, h_min)."""
        y = self._y
        v, gamma, h, x, alpha, t_s = (float(e) for e in y[:6])
        sink = abs(v * math.sin(gamma))
        reached = self._touchdown_y is not None
        ok = (reached and not self.envelope_exit and abs(h) <= self.tol["h_ft"]
              and abs(math.degrees(gamma)) < self.tol["gamma_deg"] and sink < self.tol["sink_ftps"])
        return {"touchdown": {
            "h_ft": h, "gamma_deg": math.degrees(gamma), "sink_rate_ftps": sink,
            "downrange_ft": x, "ok": bool(ok), "reached_x_final": reached, "time_s": t_s,
            "v_ftps": v, "alpha_deg": math.degrees(alpha), "h_min_ft": self.h_min_ft,
            "envelope_exit": self.envelope_exit or None,
            "requirement": {"h_abs_max_ft": self.tol["h_ft"], "gamma_abs_max_deg": self.tol["gamma_deg"],
                            "sink_rate_max_ftps": self.tol["sink_ftps"]}}}

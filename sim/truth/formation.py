"""Formation truth: chief and deputy in ECI under point mass + J2 (docs/j2formation.md).

State: [R_c, V_c, R_d, V_d] (km, km/s, ECI), integrated by RK4 at ``substeps`` steps per flight
cycle; the deputy's control acceleration is held constant in the chief's LVLH frame over the
cycle and rotated to ECI at every derivative evaluation. Accuracy: ≤ 1 m over one orbit against
DOP853 at rtol 1e-12 at 1 s steps (tests/test_j2formation.py).

The sensor measures [ρ, ρ̇] of the deputy in LVLH (converted from the two ECI states) and the
chief's Xu–Wang parameters [r, v_x, h, Ω, i, θ]: the flight software never sees the ECI states.
The cost J of the tracking error e = [ρ − ρ_d, ρ̇ − ρ̇_d] is integrated alongside, with the
reference of the flight model (an evaluation, not something the flight software receives).
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

from fsw.errors import ConfigError
from fsw.orbital import RE_KM, gravity
from sim.truth import formation_native as native
from sim.truth import plant_native
from sim.truth.integrators import half_quadratic, rk4_step_t
from sim.truth.orbit_frames import (chief_parameters, elements_to_eci, lvlh_basis,
                                   lvlh_change_to_eci, relative_lvlh)

_Z = np.array([0.0, 0.0, 1.0])
BODY_STATE_NAMES = tuple(f"{body}_{q}" for body in ("chief", "deputy")
                         for q in ("rx", "ry", "rz", "vx", "vy", "vz"))
FORMATION_KEYS = ("chief", "deputy")
#: optional: a constant differential acceleration on the deputy, LVLH km/s² (x radial, y along
#: track, z cross track), that the flight software is not told about (e.g. differential drag)
DISTURBANCE_KEY = "disturbance"
ELEMENT_KEYS = ("a_km", "e", "i_deg", "raan_deg", "argp_deg", "f_deg")


def _elements(table: Any, which: str) -> tuple[np.ndarray, np.ndarray]:
    if not isinstance(table, dict) or sorted(table) != sorted(ELEMENT_KEYS):
        raise ConfigError(f"key 'truth_params.{which}': expected a table with {list(ELEMENT_KEYS)}, "
                          f"got {table!r}")
    for key in ELEMENT_KEYS:
        value = table[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"key 'truth_params.{which}.{key}': {value!r}, expected a finite number")
    a, e = float(table["a_km"]), float(table["e"])
    if not (0 <= e < 1) or a * (1 - e) <= RE_KM:
        raise ConfigError(f"key 'truth_params.{which}': a = {a} km, e = {e}: the perigee "
                          f"a(1 − e) = {a * (1 - e):.1f} km is not above the Earth's surface "
                          f"(R_e = {RE_KM} km), or the orbit is not elliptic (0 <= e < 1)")
    d = math.radians
    return elements_to_eci(a, e, d(table["i_deg"]), d(table["raan_deg"]), d(table["argp_deg"]),
                           d(table["f_deg"]))


class FormationTruth:
    """Chief and deputy in ECI with J2; the deputy thrusts in the chief's LVLH frame."""

    #: Outcome kind of its runs (:mod:`sim.truth.outcomes`).
    OUTCOME = "tracking"

    frame = "ECI"
    state_names = BODY_STATE_NAMES
    state_units = ("km", "km", "km", "km/s", "km/s", "km/s") * 2

    def __init__(self, r_c: np.ndarray, v_c: np.ndarray, r_d: np.ndarray, v_d: np.ndarray,
                 tf_s: float, substeps: int, q: np.ndarray, r: np.ndarray,
                 reference: Callable[[float], np.ndarray],
                 native_reference: tuple[float, float, float] | None = None,
                 disturbance: np.ndarray | None = None) -> None:
        self._y = np.concatenate([r_c, v_c, r_d, v_d, [0.0, 0.0]])
        #: the unmodelled LVLH acceleration added to the command's (km/s²; None: none)
        self.disturbance = None if disturbance is None or not np.any(disturbance) else \
            np.asarray(disturbance, dtype=float)
        #: (r_d km, n rad/s, φ_d rad) of a PCO reference: the compiled path runs
        #: (sim/truth/formation_native.py); None: the readable numpy path.
        self._native = native_reference
        self.path = "numpy" if native_reference is None else "numba"
        self.t_ns = 0
        self.envelope_exit = ""
        self._tf_ns = tf_s * 1e9
        self.substeps = int(substeps)
        self._q, self._r = q, r
        self._reference = reference
        if native_reference is not None:
            self._warm_compiled()

    def _warm_compiled(self) -> None:
        """Run the compiled cycle and measurement once on scratch copies (zero input, zero
        step): numba loads a compiled function from its cache at its first call, which is paid
        here, at construction, and not inside the first flight cycle."""
        u = np.zeros(3)
        native.formation_cycle(self._y.copy(), u, self._q, plant_native.half_quadratic(u, self._r),
                               0.0, 0.0, 1, *self._native)
        native.measurement(self._y.copy(), np.empty(12))

    @classmethod
    def from_scenario(cls, plant: Any, x0: Any, tf: float, substeps: int, q: np.ndarray,
                      r: np.ndarray, params: dict[str, Any], kernel: str = "numba"
                      ) -> "FormationTruth":
        """Build from ``truth_params`` = {chief = {elements}, deputy = {elements}} and optionally
        ``disturbance`` = [a_x, a_y, a_z] (:data:`DISTURBANCE_KEY`); the compiled path when
        ``kernel = "numba"`` and the plant's reference is a PCO (``plant.pco_parameters()``)."""
        if not hasattr(plant, "reference") or getattr(plant, "n", None) != 6:
            raise ConfigError(f"key 'truth': \"formation\" flies a chief and a deputy in ECI "
                              f"and needs a relative-motion plant (6 states, a reference orbit); "
                              f"plant '{getattr(plant, 'name', plant)}' is not one (truth = "
                              f"\"plant\" flies its own f(x))")
        params = dict(params)
        disturbance = _disturbance(params.pop(DISTURBANCE_KEY, None))
        unknown = sorted(set(params) - set(FORMATION_KEYS))
        if unknown or set(params) != set(FORMATION_KEYS):
            raise ConfigError(f"key 'truth_params': expected {list(FORMATION_KEYS)} element tables "
                              f"(and optionally {DISTURBANCE_KEY!r}), "
                              f"got {sorted(params)}")
        r_c, v_c = _elements(params["chief"], "chief")
        r_d, v_d = _elements(params["deputy"], "deputy")
        native = (tuple(plant.pco_parameters()) if kernel == "numba"
                  and hasattr(plant, "pco_parameters") else None)
        return cls(r_c, v_c, r_d, v_d, tf, substeps, q, r, plant.reference, native, disturbance)

    # --- dynamics -----------------------------------------------------------------------
    def _relative(self, y: np.ndarray) -> np.ndarray:
        return relative_lvlh(y[0:3], y[3:6], gravity(y[0:3], _Z), y[6:9], y[9:12])

    def _deriv(self, y: np.ndarray, u_lvlh: np.ndarray, half_uru: float, t_s: float) -> np.ndarray:
        c = lvlh_basis(y[0:3], y[3:6])
        out = np.empty(14)
        out[0:3] = y[3:6]
        out[3:6] = gravity(y[0:3], _Z)
        out[6:9] = y[9:12]
        out[9:12] = gravity(y[6:9], _Z) + c.T @ u_lvlh
        e = self._relative(y) - self._reference(t_s)
        out[12] = 0.5 * float(e @ self._q @ e)
        out[13] = half_uru
        return out

    def propagate(self, u: np.ndarray, dt_ns: int) -> None:
        """Advance one flight cycle with the LVLH command ``u`` (km/s²) held."""
        h = dt_ns * 1e-9 / self.substeps
        u = np.asarray(u, dtype=float)
        force = u if self.disturbance is None else u + self.disturbance   # the cost is u's
        y = self._y
        t0_s = self.t_ns * 1e-9
        if self._native is not None:                  # y advanced in place
            native.formation_cycle(y, force, self._q, plant_native.half_quadratic(u, self._r),
                                   t0_s, h, self.substeps, *self._native)
        else:
            half_uru = half_quadratic(u, self._r)

            def deriv(t_s: float, yy: np.ndarray) -> np.ndarray:
                return self._deriv(yy, force, half_uru, t_s)

            for i in range(self.substeps):
                y = rk4_step_t(deriv, t0_s + i * h, y, h)
        self._y = y
        self.t_ns += int(dt_ns)
        for name, i in (("chief", 0), ("deputy", 6)):
            radius = math.hypot(*y[i:i + 3].tolist())     # (cheaper than np.linalg.norm)
            if radius <= RE_KM and not self.envelope_exit:
                self.envelope_exit = (f"left the envelope at t = {self.t_ns * 1e-9:g} s: the "
                                      f"{name} is at |r| = {radius:.1f} km, below the Earth's "
                                      f"surface (R_e = {RE_KM} km)")

    def perturb(self, dx: np.ndarray) -> None:
        """Move the deputy's LVLH relative state by ``dx`` = [Δρ, Δρ̇] (km, km/s), the chief
        held: a process-noise kick (:mod:`sim.environment.process_noise`)."""
        y = self._y
        d_r, d_v = lvlh_change_to_eci(y[0:3], y[3:6], gravity(y[0:3], _Z), dx[0:3], dx[3:6])
        y[6:9] += d_r
        y[9:12] += d_v

    # --- the truth interface -------------------------------------------------------------
    @property
    def state(self) -> np.ndarray:
        """ECI states of both bodies [R_c, V_c, R_d, V_d] (km, km/s)."""
        return self._y[:12].copy()

    @property
    def state_and_costs(self) -> np.ndarray:
        """:attr:`state`, then the two running costs so far (one new array: what the loop's
        track keeps a cycle)."""
        return self._y.copy()

    @property
    def done(self) -> bool:
        return self.t_ns >= self._tf_ns or bool(self.envelope_exit)

    def measurement(self) -> tuple[np.ndarray, None]:
        """([ρ, ρ̇, chief r, v_x, h, Ω, i, θ], no schedule value)."""
        y = self._y
        if self._native is not None:
            out = np.empty(12)
            native.measurement(y, out)
            return out, None
        return np.concatenate([self._relative(y), chief_parameters(y[0:3], y[3:6])]), None

    @property
    def state_cost(self) -> float:
        return float(self._y[12])

    @property
    def control_cost(self) -> float:
        return float(self._y[13])

    def terminal_state(self) -> np.ndarray:
        """Tracking error at the current time (for the terminal cost)."""
        return self._relative(self._y) - self._reference(self.t_ns * 1e-9)

    def outcome(self) -> dict[str, Any]:
        """``tracking``: position and velocity error at the current time, measured in the truth."""
        e = self.terminal_state()
        return {"tracking": {"position_error_m": float(np.linalg.norm(e[:3]) * 1e3),
                             "velocity_error_mps": float(np.linalg.norm(e[3:]) * 1e3),
                             "t_s": self.t_ns * 1e-9},
                "envelope_exit": self.envelope_exit or None}


def _disturbance(value: Any) -> np.ndarray | None:
    """``truth_params.disturbance``: three finite LVLH accelerations (km/s²), or None."""
    if value is None:
        return None
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ConfigError(f"key 'truth_params.{DISTURBANCE_KEY}': expected three finite LVLH "
                          f"accelerations [radial, along track, cross track] in km/s², got "
                          f"{value!r}")
    return arr

"""RLV approach and landing, flight model in downrange (seed 3.1–3.2, eqs. 3.9–3.15).

Independent variable: downrange X (ft), 0 → X_f. States x = [v ft/s, γ rad, h ft, t s, α rad]
(``RlvDownrange``) or x = [v, γ, h, α] without t (``RlvDownrange4``); control u = α̇ (rad/s).
With a = S/m (ft²/slug), ρ = ρ0 e^{−h/H}, C_L = C_L0 α, C_D = C_D0 + K C_L²:

    v' = −ρ a v C_D / (2 cos γ) − g tan γ / v
    γ' =  ρ a C_L / (2 cos γ) − g / v²
    h' =  tan γ
    t' =  1 / (v cos γ)
    α' =  u / (v cos γ)

SDC factorization (seed 3.15 with its A(1,1) typo fixed: the last term has ρ0, not ρ), with
c = cos γ, e = e^{−h/H}, E(h) = (1 − e)/h (→ 1/H at h = 0), T(γ) = tan γ / γ (→ 1 at γ = 0):

    A11 = −a [ρ0 e (C_D0 + K C_L0² α²) + ρ0 C_D0] / (4c)      A12 = −g T(γ) / v
    A13 =  a ρ0 C_D0 v E(h) / (4c)                              A15 = −a ρ0 e K C_L0² v α / (4c)
    A21 = −g / v³                                               A23 = −a ρ0 C_L0 α E(h) / (4c)
    A25 =  a ρ0 C_L0 (e + 1) / (4c)                             A32 = T(γ)
    A41 =  1 / (v² c)                                           B5  = 1 / (v c)

The C_D0 drag is split between v and h, the α² drag between v and α, the lift between h and α:
each split is exact (tests/test_plants.py checks A(x)x = f(x) on the envelope and at γ = 0,
h = 0). Envelope: v > 0, |γ| < 90°.
"""

from __future__ import annotations

import math

import numpy as np

from fsw.plant import BatchedModel, CompiledModel, Plant, ScheduleRate

RLV_PARAMS = {
    "rho0": 0.0027,        # slug/ft³, sea-level density
    "H": 27887.1,          # ft, scale height (8.5 km)
    "CL0": 2.3,            # 1/rad, lift slope
    "CD0": 0.0975,         # zero-lift drag
    "K": 0.1819,           # induced-drag factor
    "S_over_m": 0.912,     # ft²/slug
    "g": 32.174,           # ft/s²
}


def _tan_over(gamma: float) -> float:
    """tan γ / γ, by its limit 1 (+ γ²/3) near γ = 0."""
    return 1.0 + gamma * gamma / 3.0 if abs(gamma) < 1e-6 else math.tan(gamma) / gamma


def _one_minus_exp_over(h: float, scale: float) -> float:
    """(1 − e^{−h/H}) / h, by its limit 1/H near h = 0 (expm1 keeps it accurate)."""
    return 1.0 / scale if h == 0.0 else -math.expm1(-h / scale) / h


class RlvDownrange(Plant, CompiledModel, BatchedModel, ScheduleRate):
    """Five-state RLV flight model in downrange: [v, γ, h, t, α], u = α̇."""

    name = "rlv"
    state_names = ("v", "gamma", "h", "t", "alpha")
    measured_states = ("v", "h")               # air data and a radar altimeter
    state_units = ("ft/s", "rad", "ft", "s", "rad")
    control_names = ("alpha_rate",)
    control_units = ("rad/s",)
    params = dict(RLV_PARAMS)
    schedule = ("X", "ft")
    defaults = {
        "x0": [300.0, math.radians(-30.0), 10000.0, 0.0, math.radians(10.0)],
        "Q": [0.0, 0.0, 0.0, 1e-6, 1.0],
        "R": [1.0],
        "S_f": [0.0, 1e6, 1e3, 0.0, 0.0],
        "tf": 20000.0,     # X_f, ft
        "dt": 20.0,        # ft between gain-table rows
    }
    _I_T = 3               # index of t (absent in the four-state variant)
    has_native_model = True  # A, B compiled: fsw.plants.rlv_native

    def native_sdc(self):
        """A(x), B(x) compiled (:mod:`fsw.plants.rlv_native`); on the compiled model only."""
        if not self._sdc_methods_of(RlvDownrange):
            return None
        from fsw.native.sdc import NativeSdc
        from fsw.plants import rlv_native as native

        if self.n == 5:
            return NativeSdc(native.a_native_5, native.b_native_5, native.context_of(self.p),
                             5, 1)
        return NativeSdc(native.a_native_4, native.b_native_4, native.context_of(self.p), 4, 1)

    def schedule_rate(self, x: np.ndarray) -> float:
        """dX/dt = v cos γ, ft/s."""
        return float(x[0] * math.cos(x[1]))

    def _aero(self, x: np.ndarray) -> tuple[float, ...]:
        p = self.p
        v, gamma, h, alpha = x[0], x[1], x[2], x[-1]
        c = math.cos(gamma)
        e = math.exp(-h / p["H"])
        return v, gamma, h, alpha, c, e, p["S_over_m"], p["rho0"]

    def f(self, x: np.ndarray) -> np.ndarray:
        p = self.p
        v, gamma, h, alpha, c, e, a, rho0 = self._aero(x)
        rho = rho0 * e
        cl = p["CL0"] * alpha
        cd = p["CD0"] + p["K"] * cl * cl
        out = np.zeros(self.n)
        out[0] = -rho * a * v * cd / (2.0 * c) - p["g"] * math.tan(gamma) / v
        out[1] = rho * a * cl / (2.0 * c) - p["g"] / (v * v)
        out[2] = math.tan(gamma)
        if self.n == 5:
            out[3] = 1.0 / (v * c)
        return out

    def A(self, x: np.ndarray) -> np.ndarray:
        p = self.p
        v, gamma, h, alpha, c, e, a, rho0 = self._aero(x)
        cl0, cd0, k, g = p["CL0"], p["CD0"], p["K"], p["g"]
        eh = _one_minus_exp_over(h, p["H"])
        ia = self.n - 1                       # index of α
        out = np.zeros((self.n, self.n))
        out[0, 0] = -a * (rho0 * e * (cd0 + k * cl0 * cl0 * alpha * alpha) + rho0 * cd0) / (4.0 * c)
        out[0, 1] = -g * _tan_over(gamma) / v
        out[0, 2] = a * rho0 * cd0 * v * eh / (4.0 * c)
        out[0, ia] = -a * rho0 * e * k * cl0 * cl0 * v * alpha / (4.0 * c)
        out[1, 0] = -g / (v * v * v)
        out[1, 2] = -a * rho0 * cl0 * alpha * eh / (4.0 * c)
        out[1, ia] = a * rho0 * cl0 * (e + 1.0) / (4.0 * c)
        out[2, 1] = _tan_over(gamma)
        if self.n == 5:
            out[3, 0] = 1.0 / (v * v * c)
        return out

    def B(self, x: np.ndarray) -> np.ndarray:
        out = np.zeros((self.n, 1))
        out[-1, 0] = 1.0 / (x[0] * math.cos(x[1]))
        return out


    # --- batched (K states at once): the same expressions on arrays ----------------------
    def f_batch(self, xs: np.ndarray) -> np.ndarray:
        p = self.p
        v, gamma, h, alpha = xs[:, 0], xs[:, 1], xs[:, 2], xs[:, -1]
        c = np.cos(gamma)
        rho = p["rho0"] * np.exp(-h / p["H"])
        cl = p["CL0"] * alpha
        cd = p["CD0"] + p["K"] * cl * cl
        a = p["S_over_m"]
        out = np.zeros_like(xs)
        out[:, 0] = -rho * a * v * cd / (2.0 * c) - p["g"] * np.tan(gamma) / v
        out[:, 1] = rho * a * cl / (2.0 * c) - p["g"] / (v * v)
        out[:, 2] = np.tan(gamma)
        if self.n == 5:
            out[:, 3] = 1.0 / (v * c)
        return out

    def A_batch(self, xs: np.ndarray) -> np.ndarray:
        p = self.p
        v, gamma, h, alpha = xs[:, 0], xs[:, 1], xs[:, 2], xs[:, -1]
        a, rho0, cl0, cd0, k, g = p["S_over_m"], p["rho0"], p["CL0"], p["CD0"], p["K"], p["g"]
        c = np.cos(gamma)
        e = np.exp(-h / p["H"])
        small = np.abs(gamma) < 1e-6
        tan_over = np.where(small, 1.0 + gamma * gamma / 3.0,
                            np.tan(gamma) / np.where(small, 1.0, gamma))
        eh = np.where(h == 0.0, 1.0 / p["H"], -np.expm1(-h / p["H"]) / np.where(h == 0.0, 1.0, h))
        ia = self.n - 1
        out = np.zeros((xs.shape[0], self.n, self.n))
        out[:, 0, 0] = -a * (rho0 * e * (cd0 + k * cl0 * cl0 * alpha * alpha) + rho0 * cd0) / (4.0 * c)
        out[:, 0, 1] = -g * tan_over / v
        out[:, 0, 2] = a * rho0 * cd0 * v * eh / (4.0 * c)
        out[:, 0, ia] = -a * rho0 * e * k * cl0 * cl0 * v * alpha / (4.0 * c)
        out[:, 1, 0] = -g / (v * v * v)
        out[:, 1, 2] = -a * rho0 * cl0 * alpha * eh / (4.0 * c)
        out[:, 1, ia] = a * rho0 * cl0 * (e + 1.0) / (4.0 * c)
        out[:, 2, 1] = tan_over
        if self.n == 5:
            out[:, 3, 0] = 1.0 / (v * v * c)
        return out

    def B_batch(self, xs: np.ndarray) -> np.ndarray:
        out = np.zeros((xs.shape[0], self.n, 1))
        out[:, -1, 0] = 1.0 / (xs[:, 0] * np.cos(xs[:, 1]))
        return out


class RlvDownrange4(RlvDownrange):
    """Four-state variant without t: [v, γ, h, α] (column 4 of the five-state A is zero, so
    dropping t is exact for the control; the seed's Q weight on t goes with it)."""

    name = "rlv4"
    state_names = ("v", "gamma", "h", "alpha")
    measured_states = ("v", "h")               # air data and a radar altimeter
    state_units = ("ft/s", "rad", "ft", "rad")
    defaults = {
        "x0": [300.0, math.radians(-30.0), 10000.0, math.radians(10.0)],
        "Q": [0.0, 0.0, 0.0, 1.0],
        "R": [1.0],
        "S_f": [0.0, 1e6, 1e3, 0.0],
        "tf": 20000.0,
        "dt": 20.0,
    }

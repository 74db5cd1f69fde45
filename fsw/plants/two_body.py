"""Normalized two-body motion of one satellite (seed 4.1.4, eq. 4.9 onward).

Units: length R = 9000 km, time √(R³/μ) = 1352.4 s; state x = [r (3), v (3)] in an inertial
frame, control u = thrust acceleration (3), one unit = 4.921 m/s².

    ṙ = v,  v̇ = −r/|r|³ + u

SDC: A(x) = [[0, I], [−I/|r|³, 0]], B = [0; I] (exact; |r| > 0 on the whole envelope). No
constant split is declared: Algorithm 1 takes A0 = A(x_initial).
"""

from __future__ import annotations

import numpy as np

from fsw.plant import CompiledModel, Plant


class TwoBody(Plant, CompiledModel):
    """One satellite in normalized two-body motion, thrust-controlled."""

    name = "two_body"
    state_names = ("rx", "ry", "rz", "vx", "vy", "vz")
    measured_states = ("rx", "ry", "rz")     # position fixes
    state_units = ("R", "R", "R", "R/TU", "R/TU", "R/TU")
    control_names = ("ax", "ay", "az")
    control_units = ("R/TU^2",) * 3
    defaults = {
        "x0": [1.222, 0.0, 0.0, 0.0, 0.9405, 0.0],
        "Q": [1200.0, 1100.0, 1600.0, 0.0, 0.0, 0.0],
        "R": [1.0, 1.0, 1.0],
        "S_f": [1000.0, 1000.0, 1000.0, 0.0, 0.0, 0.0],
        "tf": 8.0,
        "dt": 0.005,
    }

    _B = np.vstack([np.zeros((3, 3)), np.eye(3)])
    has_native_model = True        # A, B compiled: fsw.plants.two_body_native (to rounding)

    def native_sdc(self):
        """A(x), B compiled (:mod:`fsw.plants.two_body_native`); on the compiled model only."""
        if not self._sdc_methods_of(TwoBody):
            return None
        from fsw.native.sdc import NativeSdc
        from fsw.plants.acceleration_input_native import b_acceleration_input
        from fsw.plants.two_body_native import a_native

        return NativeSdc(a_native, b_acceleration_input, np.zeros(1), 6, 3)

    def f(self, x: np.ndarray) -> np.ndarray:
        r = x[:3]
        out = np.empty(6)
        out[:3] = x[3:]
        out[3:] = -r / np.linalg.norm(r) ** 3
        return out

    def A(self, x: np.ndarray) -> np.ndarray:
        a = np.zeros((6, 6))
        a[0, 3] = a[1, 4] = a[2, 5] = 1.0
        g = -1.0 / np.linalg.norm(x[:3]) ** 3
        a[3, 0] = a[4, 1] = a[5, 2] = g
        return a

    def B(self, x: np.ndarray) -> np.ndarray:
        return self._B

"""Worked example of a user plant: the Van der Pol oscillator, driven through its velocity.

    ẋ1 = x2
    ẋ2 = −ω² x1 + μ (1 − x1²) x2 + u

SDC factorization (exact): A(x) = [[0, 1], [−ω², μ (1 − x1²)]], B = [0; 1].
Declared constant split: A0 = A(0) (the linearization at the origin), ΔA = [[0, 0], [0, −μ x1²]].

Run it with ``thetad run scenarios/van_der_pol.py`` (add ``--controller fsdre`` for the baseline,
``--set plant_params.mu=2.0`` to change a parameter, ``--set 'x0=[1.5, 0.0]'`` to change the start).
"""

from __future__ import annotations

import numpy as np

from fsw.plant import DeclaredSplit, Plant


class VanDerPol(Plant, DeclaredSplit):
    """Van der Pol oscillator with a force input on the velocity equation."""

    name = "van_der_pol"
    state_names = ("position", "velocity")
    state_units = ("m", "m/s")
    control_names = ("accel",)
    control_units = ("m/s^2",)
    params = {"mu": 1.0, "omega": 1.0}
    defaults = {
        "x0": [2.0, 0.0],
        "Q": [1.0, 1.0],
        "R": [1.0],
        "S_f": [10.0, 10.0],
        "tf": 10.0,
        "dt": 0.01,
    }

    def f(self, x: np.ndarray) -> np.ndarray:
        mu, om = self.p["mu"], self.p["omega"]
        return np.array([x[1], -om * om * x[0] + mu * (1.0 - x[0] ** 2) * x[1]])

    def A(self, x: np.ndarray) -> np.ndarray:
        mu, om = self.p["mu"], self.p["omega"]
        return np.array([[0.0, 1.0], [-om * om, mu * (1.0 - x[0] ** 2)]])

    def B(self, x: np.ndarray) -> np.ndarray:
        return np.array([[0.0], [1.0]])

    def A0(self) -> np.ndarray:
        return self.A(np.zeros(2))

    def g0(self) -> np.ndarray:
        return self.B(np.zeros(2))


PLANT = VanDerPol

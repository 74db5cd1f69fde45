"""The seed's two-dimensional benchmark (section 2.4, eqs. 2.86–2.87).

    ẋ1 = x1 − x1³ + x2 + u1
    ẋ2 = x1 + x1² x2 − x2 + u2

SDC: A(x) = A0 + ΔA(x), A0 = [[1, 1], [1, −1]], ΔA = diag(−x1², x1²); B = g0 = I.
States and controls are dimensionless (the seed gives no units).
"""

from __future__ import annotations

import numpy as np

from fsw.plant import BatchedModel, CompiledModel, DeclaredSplit, Plant


class Benchmark2D(Plant, DeclaredSplit, CompiledModel, BatchedModel):
    """The 2-D benchmark of seed section 2.4, with its declared constant split."""

    name = "benchmark2d"
    state_names = ("x1", "x2")
    measured_states = ("x1",)                 # a position sensor, no rate sensor
    state_units = ("1", "1")
    control_names = ("u1", "u2")
    control_units = ("1/s", "1/s")
    defaults = {
        "x0": [1.0, -1.0],
        "Q": [1.0, 1.0],
        "R": [2.0, 2.0],
        "S_f": [5.0, 5.0],
        "tf": 4.0,
        "dt": 0.001,
    }

    has_native_model = True                 # A, B compiled: fsw.plants.benchmark2d_native
    _A0 = np.array([[1.0, 1.0], [1.0, -1.0]])
    _B = np.eye(2)

    def f(self, x: np.ndarray) -> np.ndarray:
        return np.array([x[0] - x[0] ** 3 + x[1], x[0] + x[0] ** 2 * x[1] - x[1]])

    def A(self, x: np.ndarray) -> np.ndarray:
        s = x[0] * x[0]
        return np.array([[1.0 - s, 1.0], [1.0, -1.0 + s]])

    def B(self, x: np.ndarray) -> np.ndarray:
        return self._B

    def f_batch(self, xs: np.ndarray) -> np.ndarray:
        x1, x2 = xs[:, 0], xs[:, 1]
        return np.stack([x1 - x1 ** 3 + x2, x1 + x1 ** 2 * x2 - x2], axis=1)

    def A_batch(self, xs: np.ndarray) -> np.ndarray:
        s = xs[:, 0] * xs[:, 0]
        out = np.empty((xs.shape[0], 2, 2))
        out[:, 0, 0] = 1.0 - s
        out[:, 0, 1] = 1.0
        out[:, 1, 0] = 1.0
        out[:, 1, 1] = -1.0 + s
        return out

    def B_batch(self, xs: np.ndarray) -> np.ndarray:
        return np.broadcast_to(self._B, (xs.shape[0], 2, 2))

    def native_sdc(self):
        if not self._sdc_methods_of(Benchmark2D):
            return None
        from fsw.native.sdc import NativeSdc
        from fsw.plants import benchmark2d_native as native

        return NativeSdc(native.a_native, native.b_native, np.zeros(1), 2, 2)

    def A0(self) -> np.ndarray:
        return self._A0

    def g0(self) -> np.ndarray:
        return self._B

"""Where a discrete law freezes the plant's SDC matrices over one sample (docs/method.md,
"Where a sample is linearized").

Both discrete laws sample A(x), B(x) frozen over a sample of length h (the table's
``sample_step``, in the schedule's unit: s, or ft of downrange for the RLV). Frozen at the
sample's start x_k (``"start"``), the sampled model's one-sample prediction is first-order
accurate: its local error is O(h²). Frozen at the state predicted half a sample ahead
(``"midpoint"``, default),

    x̄ = Φ½ x_k + Γ½ u_prev,   (Φ½, Γ½) = the ZOH of (A(x_k), B(x_k)) over h/2,

the start-frozen model's own solution with the law's previous command held, the local error is
O(h³): with f(x, u) = A(x)x + B(x)u, h·A(x̄)x_k and h·B(x̄)u supply the h²/2·(∂A/∂x·f)x and
h²/2·(∂B/∂x·f)u parts of the exact flow's h²/2·(∂f/∂x)f that a frozen A(x_k) leaves out, and
x̄ is off the true midpoint by O(h²) (the frozen model, and u_prev for u_k). The prediction is
an exponential rather than an Euler half-step because at large states h·‖A‖ is not small (the
2-D benchmark from x0 = (10, 10) at 20 Hz: h/2·‖A‖ ≈ 2.5, where an Euler half-step
overshoots). It costs one more evaluation of A and B and one more exponential per cycle.
``u_prev`` is the law's own last finite command (zero after a reset), before any feed-forward
or limiting the flight software adds: the input of the model the law is designed on (also when
the flight software does not fly it: an overrun hold, a mode without the law). A prediction
that is not finite (an overflow at an extreme state) falls back to the sample's start.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from fsw.errors import ConfigError
from fsw.gains import sampling
from fsw.interfaces import all_finite
from fsw.plant import Plant

#: Where a discrete law freezes A(x), B(x) over a sample; "start" is what logs recorded without
#: the key replay with.
FREEZE_POINTS = ("midpoint", "start")


class SamplePoint:
    """The state at which a discrete law freezes A and B for the sample it commands, and the
    previous command the prediction holds."""

    def __init__(self, plant: Plant, h: float, how: str,
                 predict: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float],
                                   np.ndarray] = sampling.held_state) -> None:
        if how not in FREEZE_POINTS:
            raise ConfigError(f"key 'discrete_freeze': {how!r}, expected one of "
                              f"{list(FREEZE_POINTS)}")
        self.plant = plant
        self.how = how
        self._half = 0.5 * float(h)
        self._predict = predict       # the readable scipy one, or its compiled twin
        self._u_prev = np.zeros(plant.m)

    @property
    def half_step(self) -> float:
        """The prediction's length: h/2, or 0 when frozen at the start (a compiled step's
        argument)."""
        return 0.0 if self.how == "start" else self._half

    @property
    def u_prev(self) -> np.ndarray:
        """The command the prediction holds (m,)."""
        return self._u_prev

    def reset(self) -> None:
        """Forget the previous command (the first sample predicts with u = 0)."""
        self._u_prev = np.zeros(self.plant.m)

    def state(self, x: np.ndarray) -> np.ndarray:
        """Where A and B are frozen for the sample starting at the model state ``x`` (n,)."""
        if self.how == "start":
            return x
        x_bar = self._predict(np.ascontiguousarray(self.plant.A(x), dtype=float),
                              np.ascontiguousarray(self.plant.B(x), dtype=float),
                              np.ascontiguousarray(x, dtype=float), self._u_prev, self._half)
        return x_bar if all_finite(x_bar) else x     # a prediction that overflowed

    def commanded(self, u: np.ndarray) -> None:
        """Record the law's command ``u`` (m,) for the next sample's prediction; a non-finite
        one (which the flight software does not fly: it holds its last command) is not kept."""
        if all_finite(u):
            self._u_prev = np.array(u, dtype=float)

"""Truth for plants without a separate truth model: the plant's own ẋ = f(x) + B(x) u.

Integrated by classical RK4 with ``substeps`` fixed steps per flight cycle, the command held
constant (zero-order hold) over the cycle. The running cost ½ xᵀ Q x and ½ uᵀ R u are integrated
alongside as two extra states, with the same steps, so J is exact to the integrator's order.
Accuracy on the 2-D benchmark at 1 ms cycles and 4 substeps: ~1e-12 against DOP853 at
rtol 1e-13 (tests/test_truth.py).
"""

from __future__ import annotations

import numpy as np

from fsw.errors import ConfigError
from fsw.plant import B_batch, Plant, f_batch
from sim.truth import plant_native
from sim.truth.integrators import half_quadratic, rk4_cycle


class PlantTruth:
    """Truth state of one plant, propagated cycle by cycle.

    Parameters
    ----------
    plant : Plant
        Provides f(x) and B(x).
    x0 : (n,) array
        Initial state, state units.
    substeps : int
        RK4 steps per flight cycle (≥ 1).
    q, r : arrays (n, n), (m, m)
        Weights of the running cost.
    """

    #: Outcome kind of its runs (:mod:`sim.truth.outcomes`).
    OUTCOME = "final_state"

    def __init__(self, plant: Plant, x0: np.ndarray, substeps: int, q: np.ndarray,
                 r: np.ndarray, tf_s: float = float("inf"), kernel: str = "numpy") -> None:
        self.plant = plant
        #: The compiled cycle (sim/truth/plant_native.py) when ``kernel = "numba"`` and the
        #: plant has one; else None and the readable path runs.
        self._cycle = plant_native.cycle_for(plant) if kernel == "numba" else None
        #: its in-place twin (a built-in plant's), which advances the state without a new array
        self._cycle_into = plant_native.cycle_into_for(plant) if kernel == "numba" else None
        self.path = "numpy" if self._cycle is None else "numba"
        self.state_names = plant.state_names
        self.state_units = plant.state_units
        self.substeps = int(substeps)
        self.t_ns = 0
        self._tf_ns = tf_s * 1e9
        self._q = q
        self._r = r
        n = plant.n
        self._y = np.zeros(n + 2)
        self._y[:n] = x0
        self._n = n
        if self._cycle_into is not None:
            self._warm_compiled()

    def _warm_compiled(self) -> None:
        """Run a built-in plant's compiled cycle once on a scratch copy of the state (zero
        input, zero step): numba loads a compiled function from its cache at its first call,
        which is paid here, at construction, and not inside the first flight cycle. A user
        plant's own ``native_truth_cycle`` is not called before the run (it need not accept a
        zero step)."""
        u = np.zeros(self.plant.m)
        self._cycle_into(self._y.copy(), u, self._q, plant_native.half_quadratic(u, self._r),
                         0.0, 1)

    @classmethod
    def from_scenario(cls, plant: Plant, x0: np.ndarray, tf: float, substeps: int, q: np.ndarray,
                      r: np.ndarray, params: dict, kernel: str = "numba") -> "PlantTruth":
        """Build from a scenario; this truth takes no ``truth_params``."""
        if params:
            raise ConfigError(f"key 'truth_params': {sorted(params)} given, but the plant truth "
                              f"takes none")
        return cls(plant, x0, substeps, q, r, tf_s=tf, kernel=kernel)

    @property
    def x(self) -> np.ndarray:
        """Current truth state (copy), state units."""
        return self._y[: self._n].copy()

    @property
    def state(self) -> np.ndarray:
        """Current truth state (copy), state units."""
        return self.x

    @property
    def state_and_costs(self) -> np.ndarray:
        """The state, then ½ ∫ xᵀ Q x dt and ½ ∫ uᵀ R u dt so far (one new array: what the
        loop's track keeps a cycle)."""
        return self._y.copy()

    @property
    def done(self) -> bool:
        """True once t has reached tf."""
        return self.t_ns >= self._tf_ns

    def measurement(self) -> tuple[np.ndarray, None]:
        """(the state, no schedule value: the plant is scheduled on time)."""
        return self.x, None

    def terminal_state(self) -> np.ndarray:
        """State for the terminal cost: the current one."""
        return self.x

    def outcome(self) -> dict:
        """Scenario outcomes: none for a plain plant."""
        return {}

    @property
    def state_cost(self) -> float:
        """½ ∫ xᵀ Q x dt so far."""
        return float(self._y[self._n])

    @property
    def control_cost(self) -> float:
        """½ ∫ uᵀ R u dt so far."""
        return float(self._y[self._n + 1])

    def perturb(self, dx: np.ndarray) -> None:
        """Add ``dx`` (state units) to the state: a process-noise kick
        (:mod:`sim.environment.process_noise`)."""
        self._y[:self._n] += dx

    def propagate(self, u: np.ndarray, dt_ns: int) -> None:
        """Advance by one flight cycle of ``dt_ns`` nanoseconds with the command ``u`` held."""
        n = self._n
        plant = self.plant
        u = np.asarray(u, dtype=float)
        q = self._q
        if self._cycle is not None:
            half_uru = plant_native.half_quadratic(u, self._r)
            h = dt_ns * 1e-9 / self.substeps
            if self._cycle_into is not None:
                self._cycle_into(self._y, u, q, half_uru, h, self.substeps)
            else:
                self._y = self._cycle(self._y, u, q, half_uru, h, self.substeps)
            self.t_ns += int(dt_ns)
            return
        half_uru = half_quadratic(u, self._r)

        def deriv(y: np.ndarray) -> np.ndarray:
            x = y[:n]
            out = np.empty(n + 2)
            out[:n] = plant.f(x) + plant.B(x) @ u
            out[n] = 0.5 * float(x @ q @ x)
            out[n + 1] = half_uru
            return out

        self._y = rk4_cycle(deriv, self._y, dt_ns, self.substeps)
        self.t_ns += int(dt_ns)


class PlantTruthBatch:
    """K cases of :class:`PlantTruth` propagated together: the same ẏ (state, ½ xᵀQx, ½ uᵀRu)
    and the same RK4 (:func:`sim.truth.integrators.rk4_cycle`), vectorized over the cases with
    the plant's batched f and B (the campaign's fast path). Agrees with K one-case truths to
    rounding (tests/test_campaign.py).

    Parameters
    ----------
    plant : Plant
        Provides ``f_batch`` and ``B_batch``.
    x0 : (K, n) array
    substeps : int
    q, r : arrays (n, n), (m, m)
    """

    def __init__(self, plant: Plant, x0: np.ndarray, substeps: int, q: np.ndarray,
                 r: np.ndarray) -> None:
        self.plant = plant
        self.substeps = int(substeps)
        self._q, self._r = q, r
        x0 = np.asarray(x0, dtype=float)
        self._n = n = plant.n
        self._y = np.zeros((x0.shape[0], n + 2))
        self._y[:, :n] = x0

    @property
    def x(self) -> np.ndarray:
        """(K, n) states (a copy)."""
        return self._y[:, :self._n].copy()

    @property
    def state_cost(self) -> np.ndarray:
        """(K,) ½ ∫ xᵀ Q x dt so far."""
        return self._y[:, self._n].copy()

    @property
    def control_cost(self) -> np.ndarray:
        """(K,) ½ ∫ uᵀ R u dt so far."""
        return self._y[:, self._n + 1].copy()

    def propagate(self, u: np.ndarray, dt_ns: int) -> None:
        """Advance every case by one flight cycle with its command ``u[k]`` (K, m) held."""
        n, plant, q = self._n, self.plant, self._q
        half_uru = 0.5 * np.einsum("ki,ij,kj->k", u, self._r, u)

        def deriv(y: np.ndarray) -> np.ndarray:
            x = y[:, :n]
            out = np.empty_like(y)
            out[:, :n] = f_batch(plant, x) + np.einsum("kij,kj->ki", B_batch(plant, x), u)
            out[:, n] = 0.5 * np.einsum("ki,ij,kj->k", x, q, x)
            out[:, n + 1] = half_uru
            return out

        self._y = rk4_cycle(deriv, self._y, dt_ns, self.substeps)

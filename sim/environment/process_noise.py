"""Process noise on the truth: the random part of the dynamics no model holds.

Scenario table ``process_noise = {W = ..., seed = ...}``. ``W`` is a power spectral density on
the flight-model state (the state the flight software's estimator models; state units² per unit
of the plant's independent variable: per second for time-scheduled plants and the J2 formation,
per foot of downrange for the RLV), given as a full matrix, a diagonal list or a scalar. After
each flight cycle the truth's flight-model state takes a kick ξ ~ N(0, Q(Δs)), Δs the cycle's
advance of the independent variable (the cycle period in s, or the downrange flown in ft): the
white noise w of ẋ = f(x, u) + w, E[w wᵀ] = W δ(s − s'), integrated over the cycle through the
flight model's constant split F0 (taken about the run's own x0, as its gain table's A0 is),

    Q(Δs) = ∫₀^Δs e^{F0 σ} W e^{F0ᵀ σ} dσ   (Van Loan; W·Δs when F0 is not given),

and applied at the cycle's end. So a noise on the accelerations alone also moves the positions
over the cycle, as the continuous noise would (to first order in the state's excursion from the
split): the Q_d the filters assume (docs/estimation.md). Without F0 (W·Δs) a long cycle (the J2
formation's 10 s) would leave out the position-velocity coupling that a filter's Q_d has.

This is the truth side of the filter's own W (``navigation.W``): a filter's consistency (its
NEES inside its χ² band) is judged against a truth whose process noise is the W it assumes
(docs/estimation.md, "Consistency"). Without it (the default: no table) the truth is
deterministic.

``seed`` (an integer from 0 to 2**63 − 1) defaults to the sensor's seed; the kicks draw on a
stream of their own (the sensor's frames do not change when process noise is added), and vehicle
i's from ``seed + i``, as the sensors do.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from config.plan import check_covariance
from fsw.errors import ConfigError
from fsw.estimation.kalman import transition_and_noise
from fsw.weights import matrix_from_config

PROCESS_NOISE_KEYS = ("W", "seed")

#: The spawn key of the process noise's stream (the sensor's is the seed's own).
_STREAM = 1


def process_noise_density(table: dict[str, Any], n: int) -> np.ndarray | None:
    """The table's W, (n, n), checked symmetric and positive semidefinite (None: no table, or
    W all zero)."""
    unknown = sorted(set(table) - set(PROCESS_NOISE_KEYS))
    if unknown:
        raise ConfigError(f"key 'process_noise': unknown entries {unknown}; known: "
                          f"{list(PROCESS_NOISE_KEYS)}")
    if not table:
        return None
    if "W" not in table:
        raise ConfigError("key 'process_noise.W': missing (the process noise's power spectral "
                          "density on the flight-model state)")
    W = matrix_from_config(table["W"], n, "process_noise.W")
    check_covariance(W, "process_noise.W", definite=False)     # as navigation.W is checked
    return None if not np.any(W) else W


def process_noise_seed(table: dict[str, Any], sensor_seed: int) -> int:
    """The table's ``seed`` (checked), or the sensor's (the sensor checks its own)."""
    if "seed" not in table:
        return sensor_seed
    seed = table["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
        raise ConfigError(f"key 'process_noise.seed': expected an integer from 0 to 2**63 - 1, "
                          f"got {seed!r}")
    return seed


def _factor(Q: np.ndarray) -> np.ndarray:
    """L with L Lᵀ = Q, from the symmetric eigen-decomposition (a semidefinite Q, e.g. noise on
    the accelerations only, taken as it is)."""
    values, vectors = np.linalg.eigh(0.5 * (Q + Q.T))
    return vectors * np.sqrt(np.clip(values, 0.0, None))


class ProcessNoise:
    """Kicks ξ ~ N(0, Q(Δs)) on a flight-model state of ``W.shape[0]`` entries (module
    docstring); ``F0``: the flight model's constant split, (n, n), or None (Q = W·Δs)."""

    def __init__(self, W: np.ndarray, seed: int, F0: np.ndarray | None = None) -> None:
        self.W = np.array(W, dtype=float)
        self.F0 = None if F0 is None else np.array(F0, dtype=float)
        self._unit = _factor(self.W)
        self._last: tuple[float, np.ndarray] | None = None    # (Δs, its factor): a fixed cycle
        self._rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(
            seed, spawn_key=(_STREAM,))))

    def covariance(self, ds: float) -> np.ndarray:
        """Q(Δs) (state units²)."""
        if self.F0 is None:
            return self.W * ds
        return transition_and_noise(self.F0, self.W, ds)[1]

    def _factor_for(self, ds: float) -> np.ndarray:
        if self.F0 is None:
            return self._unit * np.sqrt(ds)
        if self._last is None or self._last[0] != ds:
            self._last = (ds, _factor(self.covariance(ds)))
        return self._last[1]

    def kick(self, ds: float) -> np.ndarray:
        """One cycle's kick for an advance ``ds`` of the independent variable (s or ft; a cycle
        that moved nothing, ``ds`` ≤ 0, draws nothing and kicks nothing)."""
        n = self.W.shape[0]
        if not ds > 0.0:
            return np.zeros(n)
        return self._factor_for(ds) @ self._rng.standard_normal(n)

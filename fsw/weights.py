"""Quadratic cost weights J = ½ x(tf)ᵀ S_f x(tf) + ½ ∫ (xᵀ Q x + uᵀ R u) dt, validated."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from fsw.errors import ConfigError


def matrix_from_config(value: Any, size: int, key: str) -> np.ndarray:
    """A (size, size) matrix from a config value: a full matrix, a diagonal list, or a scalar.

    Raises
    ------
    ConfigError
        Naming ``key`` when the value is not numeric or has the wrong shape.
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"key '{key}': expected a number, a list of {size} or a {size}x{size} "
                          f"matrix, got {value!r}") from exc
    if arr.ndim == 0:
        arr = np.eye(size) * float(arr)
    elif arr.ndim == 1:
        if arr.shape[0] != size:
            raise ConfigError(f"key '{key}': diagonal of length {arr.shape[0]}, expected {size}")
        arr = np.diag(arr)
    elif arr.shape != (size, size):
        raise ConfigError(f"key '{key}': shape {arr.shape}, expected ({size}, {size})")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"key '{key}': non-finite entry in {arr.tolist()}")
    return arr


def _check_symmetric(arr: np.ndarray, key: str) -> None:
    scale = max(1.0, float(np.max(np.abs(arr))))
    if np.max(np.abs(arr - arr.T)) > 1e-12 * scale:
        raise ConfigError(f"key '{key}': matrix is not symmetric: {arr.tolist()}")


@dataclass(frozen=True)
class Weights:
    """Cost weights. Q, S_f: (n, n) symmetric PSD; R: (m, m) symmetric PD."""

    Q: np.ndarray
    R: np.ndarray
    S_f: np.ndarray

    @classmethod
    def from_config(cls, q: Any, r: Any, s_f: Any, n: int, m: int) -> "Weights":
        """Build and validate the weights from config values (see :func:`matrix_from_config`).

        Raises
        ------
        ConfigError
            When Q or S_f is not symmetric positive semidefinite or R not positive definite.
        """
        q_m = matrix_from_config(q, n, "Q")
        r_m = matrix_from_config(r, m, "R")
        s_m = matrix_from_config(s_f, n, "S_f")
        for arr, key in ((q_m, "Q"), (r_m, "R"), (s_m, "S_f")):
            _check_symmetric(arr, key)
        for arr, key in ((q_m, "Q"), (s_m, "S_f")):
            lam = float(np.min(np.linalg.eigvalsh(arr)))
            if lam < -1e-12 * max(1.0, float(np.max(np.abs(arr)))):
                raise ConfigError(f"key '{key}': not positive semidefinite "
                                  f"(smallest eigenvalue {lam:.3g})")
        lam_r = float(np.min(np.linalg.eigvalsh(r_m)))
        if lam_r <= 0.0:
            raise ConfigError(f"key 'R': not positive definite (smallest eigenvalue {lam_r:.3g})")
        return cls(q_m, r_m, s_m)

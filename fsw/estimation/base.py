"""The estimator interface, its settings and what one step returns.

The model (docs/estimation.md): ẋ = f(x) + B(x) u + w, y_k = H x(s_k) + v_k, with w white of
intensity W (per unit of the plant's independent variable s: seconds, or the RLV's ft of
downrange) and v_k ~ N(0, V). Frames arrive once a flight cycle; the estimator predicts from the
last frame's s to this one's with the command issued over the interval, then updates with the
frame (continuous-discrete form).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np


class Estimate(NamedTuple):
    """One estimator step's output (a NamedTuple: cheap on the flight path).

    Attributes
    ----------
    x : (n,) array
        The estimate after this frame's update (x̂⁺), state units.
    P : (n, n) array
        Its covariance (P⁺), state units squared.
    innovation : (n_y,) array
        y − H x̂⁻ of this frame, at the entries of what the estimator reads (the frame's
        measured vector, or a frame model's prepared state; NaN: the frame was not used, or the
        entry is not measured).
    updated : bool
        Whether the frame was used (False: predicted through an unusable frame).
    """

    x: np.ndarray
    P: np.ndarray
    innovation: np.ndarray
    updated: bool


@dataclass(frozen=True)
class NavigationSettings:
    """An estimator's settings (the scenario's ``navigation`` table, resolved).

    Attributes
    ----------
    x0 : (n,) array or None
        The estimator's own initial estimate x̂⁻_0 (default: the scenario's x0; None: the first
        usable frame's measured states, zero for the others).
    P0 : (n, n) array
        Its covariance P⁻_0 (default: V when every state is measured, else the sensor's noise
        squared on every state).
    W : (n, n) array
        Process noise intensity, state units squared per unit of the independent variable.
    V : (p, p) array
        Measurement noise covariance (default: the sensor's declared noise, squared).
    H : (p, n) array
        The measurement matrix: y = H x (default: the identity, every state measured; rows of
        the identity for the states of ``measured``).
    measured : tuple of int or None
        The indices of the frame's entries the estimator reads (None: every one): y is the
        frame's measured vector at these indices.
    substeps : int
        RK4 steps of the mean's propagation per cycle (nonlinear estimators).
    h : float
        The nominal interval of one flight cycle in the independent variable (the θ-D filter's
        table is sampled over it): the period for time-scheduled plants, else ds/dt at x0 times
        the period (:class:`fsw.plant.ScheduleRate`) or the ``navigation.h`` key.
    rows : int
        Rows the θ-D filter's table may hold at most (the run's cycles and one).
    n_terms : int
        Series terms of the θ-D filter (1: the table's row alone).
    guard : str
        The θ-D filter's series guard: "truncate" (a term whose norm does not decrease is not
        used) or "off".
    kernel : str
        The θ-D filter's evaluation: "numba" (compiled) or "numpy" (the readable reference);
        the scenario's ``kernel`` key.
    disturbance : int
        Input-disturbance states appended to the plant's (0: none; else m, one per control: a
        constant d in control units with ẋ = f(x) + B(x)(u + d), ḋ = w_d; x0, P0, W and H above
        then cover the augmented state, :mod:`fsw.estimation.augmented`).
    feedforward : bool
        Whether the flight software subtracts the disturbance estimate from its command.
    """

    x0: np.ndarray | None
    P0: np.ndarray
    W: np.ndarray
    V: np.ndarray
    H: np.ndarray
    measured: tuple[int, ...] | None = None
    substeps: int = 4
    h: float = float("nan")
    rows: int = 1
    n_terms: int = 3
    guard: str = "truncate"
    kernel: str = "numpy"
    disturbance: int = 0
    feedforward: bool = False
    #: The sensor's latency in flight cycles (``navigation.delay_cycles``, default the
    #: sensor's ``delay_cycles``): a frame measures the state that many cycles back. The
    #: filter runs at the measurement's time and the estimate the law flies on is predicted
    #: forward to the frame's (:meth:`fsw.executive.flight_software.FlightSoftware.navigate`).
    delay_cycles: int = 0
    #: The flight cycle's period, s (the forward prediction's step).
    period_s: float = 0.0


def estimate_names(state_names, control_names, settings: NavigationSettings) -> tuple[str, ...]:
    """The names of an estimate's entries: the plant's states, then ``d_<control>`` for each
    input-disturbance state."""
    extra = tuple(f"d_{c}" for c in control_names) if settings.disturbance else ()
    return tuple(state_names) + extra


class Estimator(Protocol):
    """A navigation filter run once a flight cycle."""

    name: str

    def step(self, y: np.ndarray | None, s: float, u_prev: np.ndarray) -> Estimate:
        """Predict from the last frame's independent variable to ``s`` with the command
        ``u_prev`` held, then update with the measurement ``y`` (None: an unusable frame,
        predicted through)."""
        ...

    def predict(self, s: float, u_prev: np.ndarray) -> None:
        """:meth:`step`'s prediction alone (the flight software predicts before a frame
        model's preparation sets its context to the new frame)."""
        ...

    def update(self, y: np.ndarray | None) -> Estimate:
        """:meth:`step`'s update alone, after :meth:`predict`."""
        ...

    def reset(self) -> None:
        """Back to x̂⁻_0, P⁻_0, before the first frame."""
        ...

    @property
    def s(self) -> float | None:
        """The independent variable of the last frame stepped to (None: none yet)."""
        ...

    def current(self) -> Estimate:
        """The estimate as it stands (not stepped, not updated)."""
        ...

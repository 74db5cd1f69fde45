"""The continuous-discrete Kalman filter's two steps, exactly as docs/estimation.md states them:
the zero-order-hold discretization with Van Loan's process noise, and the measurement update.
Every estimator of this package propagates and updates its covariance with these."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla


def discretized(F: np.ndarray, B: np.ndarray, GWG: np.ndarray, h: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Φ, Γ, Q_d) of ẋ = F x + B u + w over an interval ``h`` (the independent variable's
    unit) with u held: Φ = e^{Fh}, Γ = ∫₀ʰ e^{Fs} ds B, Q_d = ∫₀ʰ e^{Fs} GWGᵀ e^{Fᵀs} ds, from two
    matrix exponentials (Van Loan, 1978)."""
    n, m = B.shape
    hold = np.zeros((n + m, n + m))
    hold[:n, :n], hold[:n, n:] = F, B
    e = sla.expm(hold * h)
    phi, gamma = e[:n, :n], e[:n, n:]
    van_loan = np.zeros((2 * n, 2 * n))
    van_loan[:n, :n], van_loan[:n, n:], van_loan[n:, n:] = -F, GWG, F.T
    v = sla.expm(van_loan * h)
    q_d = phi @ v[:n, n:]
    return phi, gamma, 0.5 * (q_d + q_d.T)


def transition_and_noise(F: np.ndarray, GWG: np.ndarray, h: float
                         ) -> tuple[np.ndarray, np.ndarray]:
    """(Φ, Q_d) of :func:`discretized` from Van Loan's exponential alone (Φ is its lower-right
    block transposed): for an estimator that propagates its mean otherwise and needs no Γ."""
    n = F.shape[0]
    van_loan = np.zeros((2 * n, 2 * n))
    van_loan[:n, :n], van_loan[:n, n:], van_loan[n:, n:] = -F, GWG, F.T
    v = sla.expm(van_loan * h)
    phi = v[n:, n:].T
    q_d = phi @ v[:n, n:]
    return phi, 0.5 * (q_d + q_d.T)


def predicted_covariance(P: np.ndarray, phi: np.ndarray, q_d: np.ndarray) -> np.ndarray:
    """P⁻ = Φ P⁺ Φᵀ + Q_d."""
    return phi @ P @ phi.T + q_d


def updated(x: np.ndarray, P: np.ndarray, y: np.ndarray, H: np.ndarray, V: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x̂⁺, P⁺, innovation) of the update with ``y``: L = P⁻Hᵀ(HP⁻Hᵀ + V)⁻¹,
    x̂⁺ = x̂⁻ + L(y − Hx̂⁻), P⁺ = (I − LH)P⁻."""
    innovation = y - H @ x
    s = H @ P @ H.T + V
    gain = np.linalg.solve(s, H @ P).T          # P Hᵀ S⁻¹ (S and P symmetric)
    return x + gain @ innovation, (np.eye(P.shape[0]) - gain @ H) @ P, innovation


class ContinuousDiscreteFilter:
    """The continuous-discrete cycle every estimator of this package runs: from the last
    frame's independent variable to this one's, :meth:`propagated` moves the mean and the
    covariance over the interval with the command held (each estimator its own way); then a
    usable frame updates both (:func:`updated`). Subclasses set ``name`` and define
    :meth:`propagated`; ``settings`` is a :class:`fsw.estimation.base.NavigationSettings`."""

    name = ""

    def __init__(self, settings) -> None:
        self.settings = settings
        frame = settings.H.shape[1] - settings.disturbance     # the frame's entries
        self._no_innovation = np.full(frame, np.nan)
        self._measured = None if settings.measured is None else list(settings.measured)
        self.reset()

    def reset(self) -> None:
        x0 = self.settings.x0
        #: None until the first usable frame when the settings give no x0 (it seeds x̂)
        self._x = None if x0 is None else np.array(x0, dtype=float)
        self._P = np.array(self.settings.P0, dtype=float)
        self._s: float | None = None

    @property
    def s(self) -> float | None:
        """The independent variable of the last frame stepped to (None: none yet)."""
        return self._s

    def current(self):
        """The estimate as it stands, not stepped (predicted through nothing, not updated)."""
        from fsw.estimation.base import Estimate

        x = np.full(self._P.shape[0], np.nan) if self._x is None else self._x.copy()
        return Estimate(x, self._P.copy(), self._no_innovation, False)

    def propagated(self, x: np.ndarray, P: np.ndarray, u: np.ndarray, h: float
                   ) -> tuple[np.ndarray, np.ndarray]:
        """(x̂⁻, P⁻) an interval ``h`` after (``x``, ``P``) with ``u`` held."""
        raise NotImplementedError

    def step(self, y, s: float, u_prev):
        """Predict to ``s`` with ``u_prev`` held, then update with the frame's measured vector
        ``y`` (its entries ``settings.measured`` read; None: predicted through, the estimate
        marked not updated): :meth:`predict`, then :meth:`update`."""
        self.predict(s, u_prev)
        return self.update(y)

    def predict(self, s: float, u_prev) -> None:
        """Move the estimate from the last frame's independent variable to ``s`` with ``u_prev``
        held (nothing before the first frame, or before x̂ is seeded)."""
        if self._x is not None and self._s is not None and s != self._s:
            self._x, self._P = self.propagated(self._x, self._P,
                                               np.asarray(u_prev, dtype=float), s - self._s)
        self._s = s

    def update(self, y):
        """The estimate after the frame's measured vector ``y`` (None: not updated); without an
        x0, the first usable frame seeds x̂ (its measured states; zero for the others)."""
        from fsw.estimation.base import Estimate

        if self._x is None:
            if y is None:
                return Estimate(np.full(self._P.shape[0], np.nan), self._P.copy(),
                                self._no_innovation, False)
            self._x = np.zeros(self._P.shape[0])
            frame = np.asarray(y, dtype=float)
            rows = range(frame.shape[0]) if self._measured is None else self._measured
            for i in rows:
                self._x[i] = frame[i]
        if y is None:
            return Estimate(self._x.copy(), self._P.copy(), self._no_innovation, False)
        y = np.asarray(y, dtype=float)
        if self._measured is not None:
            y = y[self._measured]
        self._x, self._P, innovation = updated(self._x, self._P, y, self.settings.H,
                                               self.settings.V)
        if self._measured is not None:
            full = self._no_innovation.copy()
            full[self._measured] = innovation
            innovation = full
        return Estimate(self._x.copy(), self._P.copy(), innovation, True)


class LinearKalman(ContinuousDiscreteFilter):
    """The continuous-discrete Kalman filter of a linear plant ẋ = F x + B u + w, y = H x + v:
    the reference every estimator reduces to on such a plant (docs/estimation.md)."""

    name = "kalman"

    def __init__(self, F: np.ndarray, B: np.ndarray, settings) -> None:
        self.F, self.B = np.asarray(F, float), np.asarray(B, float)
        super().__init__(settings)

    def propagated(self, x, P, u, h):
        phi, gamma, q_d = discretized(self.F, self.B, self.settings.W, h)
        return phi @ x + gamma @ u, predicted_covariance(P, phi, q_d)

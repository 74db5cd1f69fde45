"""Formation maneuver with J2 (seed 4.2): tracking-error dynamics of a deputy about a projected
circular orbit (PCO) reference, in the chief's LVLH frame, with the Xu–Wang J2 model.

Measurement (what the sensor delivers): [ρ (km), ρ̇ (km/s), chief r, v_x, h, Ω, i, θ] (12 values:
the deputy's LVLH relative state and the chief's Xu–Wang parameters). :meth:`J2Tracking.prepare`
turns it into the flight-model state, the tracking error e = [ρ − ρ_d(t), ρ̇ − ρ̇_d(t)] (km, km/s),
and keeps the chief parameters and t as the context of A(e).

Reference (docs/j2formation.md): ψ = n t + φ_d, ρ_d = [(r_d/2) sin ψ, r_d cos ψ, r_d sin ψ], n the
chief's mean motion. Error dynamics (u in km/s², LVLH):

    ė = A(e) e + B u_fb,   A(e) = [[0, I], [K + Γ(e_ρ), −2[ω×]]],   B = [0; I],
    K = −[α×] − [ω×]²,     Γ(e_ρ) e_ρ = g(P_d + e_ρ) − g(P_d),   P_d = r x̂ + ρ_d,

with g the point-mass + J2 gravity in LVLH. Factorizations of Γ (``rank_one`` parameter):

* 0 (default): the mean-value form Γ = ∫₀¹ ∂g/∂ρ (P_d + s e_ρ) ds, by 8-point Gauss–Legendre
  (exact to rounding for |e_ρ| ≪ r: the integrand is analytic over the segment);
* 1: the seed's rank-one form Γ = [g(P_d + e_ρ) − g(P_d)] e_ρᵀ / |e_ρ|² (Γ = ∂g/∂ρ(P_d) at e_ρ = 0).

The PCO is a Clohessy–Wiltshire solution, not a Xu–Wang one: its residual
ρ̈_d − a_XW(ρ_d, ρ̇_d) is known and fed forward (:meth:`feedforward`), so u = u_fb + u_ff.
"""

from __future__ import annotations

import math
from contextlib import contextmanager

import numpy as np

from fsw.capabilities import Mirrors
from fsw.interfaces import SensorFrame
from fsw.orbital import (MU_KM3_S2, chief_rates, cross_matrix, frame_rates, gravity,
                         gravity_gradient, lvlh_polar_axis, mean_gravity_gradient,
                         relative_acceleration)
from fsw.plant import CompiledModel, FrameModel, Plant, ReferenceModel
from fsw.plants import j2_native

_GL_S, _GL_W = j2_native.GL_S, j2_native.GL_W   # 8-point Gauss–Legendre on [0, 1]
#: B(e) = [0; I], the same array at every call (callers read it, never write it). Not marked
#: read-only: the kernels are compiled per argument type, read-only arrays being a type of
#: their own, so a read-only B would compile each kernel it reaches once more beside the other
#: plants' writable B (on a cold cache, in the test suite's compile too)
_B = np.vstack([np.zeros((3, 3)), np.eye(3)])


class J2Tracking(Plant, FrameModel, ReferenceModel, CompiledModel):
    """Tracking error of a deputy about a PCO reference, Xu–Wang J2 relative dynamics."""

    name = "j2formation"
    state_names = ("ex", "ey", "ez", "evx", "evy", "evz")
    measured_states = ("ex", "ey", "ez")     # relative navigation: the relative position
    state_units = ("km", "km", "km", "km/s", "km/s", "km/s")
    control_names = ("ux", "uy", "uz")
    control_units = ("km/s^2",) * 3
    params = {"r_d_km": 50.0, "phi_d_deg": 120.0, "chief_a_km": 6952.0, "rank_one": 0.0}
    defaults = {"Q": [1e-11, 1e-12, 1e-12, 0.0, 0.0, 0.0], "R": [1.0, 1.0, 1.0],
                "S_f": [10.0, 10.0, 10.0, 0.0, 0.0, 0.0], "dt": 10.0,
                "tf": 5770.0}   # one chief period at 10 s cycles; `horizon` overrides it
    measurement_size = 12
    has_native_model = True
    measurement_names = ("rho_x", "rho_y", "rho_z", "rho_dot_x", "rho_dot_y", "rho_dot_z",
                         "chief_r", "chief_vx", "chief_h", "chief_raan", "chief_i", "chief_theta")

    def __init__(self, **params: float) -> None:
        super().__init__(**params)
        self._adopted = None                        # a compiled preparation not unpacked yet
        self._nctx = np.zeros((4, 3, 3))           # the compiled path's context (j2_native)
        self._nref = np.zeros(6)
        self._nrates = (0.0, 0.0, 0.0, 0.0)
        self._nff = np.zeros(3)                     # the feed-forward prepare computed
        self._ff_ready = False
        self.mean_motion = math.sqrt(MU_KM3_S2 / self.p["chief_a_km"] ** 3)   # rad/s
        self.chief = np.array([self.p["chief_a_km"], 0.0, math.sqrt(MU_KM3_S2 * self.p["chief_a_km"]),
                               0.0, 0.5 * math.pi, 0.0])
        self.reference_period_s = 2.0 * math.pi / self.mean_motion    # the chief's T, s
        self._pco = self.pco_parameters()          # constants, read once (the flight path's)
        self._set_context(np.array(self.chief), 0.0)

    def native_sdc(self):
        """A(e), B compiled (:mod:`fsw.native.sdc`) over this plant's context array, which
        :meth:`prepare` and :meth:`held_context` update in place; on the compiled model only."""
        if not self._sdc_methods_of(J2Tracking):
            return None
        from fsw.native.sdc import NativeSdc
        from fsw.plants.acceleration_input_native import b_acceleration_input

        a = j2_native.a_native_rank_one if self.p["rank_one"] != 0.0 else j2_native.a_native_mean
        return NativeSdc(a, b_acceleration_input, self._nctx, 6, 3)

    def native_prepare(self):
        """:meth:`prepare` and :meth:`feedforward` compiled (``j2_native.prepare_native``, the
        same :func:`~fsw.plants.j2_native.flight_cycle`), with :meth:`native_sdc`; only when
        they are this class's own."""
        if _PREPARE.why_not(self) is not None or self.native_sdc() is None:
            return None                        # (its context is this class's (4, 3, 3) one)
        from fsw.native.sdc import NativePrepare

        return NativePrepare(j2_native.prepare_native, np.array(self._pco, dtype=float),
                             j2_native.PREPARED_SIZE, j2_native.MEASURED_SIZE)

    def adopt_prepared(self, prepared: np.ndarray, t_s: float) -> None:
        """What :meth:`prepare` keeps of a frame: the chief, t, the reference, the frame rates
        and the feed-forward (from ``j2_native.prepare_native``'s ``out``). The flight path
        keeps one copy of ``out``; :meth:`_unpack` spreads it into the plant's fields when one
        is first read or written (every method that touches them, and :attr:`chief`)."""
        self._adopted = prepared.copy()
        self.t_s = t_s
        self._ff_ready = True

    def _unpack(self) -> None:
        """The adopted preparation's values (:meth:`adopt_prepared`) in the plant's fields."""
        kept = self._adopted
        if kept is None:
            return
        self._adopted = None
        self._nref[:] = kept[9:15]
        self._nff[:] = kept[6:9]
        self._nrates = tuple(kept[21:25].tolist())
        self._chief, self._ref = kept[15:21].copy(), self._nref.copy()

    @property
    def chief(self) -> np.ndarray:
        """The chief's Xu–Wang parameters [r km, v_x km/s, h km²/s, Ω, i, θ rad] of the
        current context (the last frame's)."""
        self._unpack()
        return self._chief

    @chief.setter
    def chief(self, value: np.ndarray) -> None:
        self._unpack()
        self._chief = value

    # --- reference ---------------------------------------------------------------------
    def reference(self, t_s: float) -> np.ndarray:
        """PCO reference [ρ_d, ρ̇_d] (km, km/s) at t (s)."""
        rd, n = self.p["r_d_km"], self.mean_motion
        psi = n * t_s + math.radians(self.p["phi_d_deg"])
        s, c = math.sin(psi), math.cos(psi)
        return np.array([0.5 * rd * s, rd * c, rd * s, 0.5 * rd * n * c, -rd * n * s, rd * n * c])

    def select_model_kernel(self, kernel: str) -> str:
        path = super().select_model_kernel(kernel)
        self._set_context(np.array(self.chief), self.t_s)      # the context of the chosen path
        return path

    def pco_parameters(self) -> tuple[float, float, float]:
        """(r_d km, n rad/s, φ_d rad) of the reference (what a compiled truth evaluates)."""
        return self.p["r_d_km"], self.mean_motion, math.radians(self.p["phi_d_deg"])

    # --- flight-side hooks -------------------------------------------------------------
    def prepare(self, frame: SensorFrame) -> np.ndarray:
        """Tracking error from a 12-value measurement; keeps the chief parameters and t (the
        compiled model: context, error and feed-forward in one call, the same numbers)."""
        self._unpack()
        x = np.asarray(frame.x)
        if self.model_kernel == "numba" and x.dtype == np.float64 and x.shape == (12,):
            chief, e, t_s = np.empty(6), np.empty(6), frame.t_ns * 1e-9
            self._nrates = j2_native.flight_cycle(x, t_s, *self._pco, self._nctx, self._nref,
                                                  chief, e, self._nff)
            self.chief, self.t_s, self._ref = chief, t_s, self._nref.copy()
            self._ff_ready = True
            return e
        self._set_context(np.asarray(x[6:12], dtype=float), frame.t_ns * 1e-9)
        return np.asarray(x[:6], dtype=float) - self._ref

    def model_state(self, measured: np.ndarray, t_s: float) -> np.ndarray:
        """The tracking error e = [ρ − ρ_d(t), ρ̇ − ρ̇_d(t)] of a 12-value measurement (km, km/s)."""
        return np.asarray(measured[:6], dtype=float) - self.reference(t_s)

    def feedforward(self) -> np.ndarray:
        """u_ff = ρ̈_d − a_XW(ρ_d, ρ̇_d): the acceleration that keeps the deputy on the reference
        (the PCO's ρ̈_d = −n² ρ_d)."""
        self._unpack()
        ref = self._ref
        if self.model_kernel == "numba":
            if self._ff_ready:                     # computed with the context by prepare
                return self._nff.copy()
            out = np.empty(3)
            j2_native.feedforward(self.chief[0], ref, self.mean_motion, *self._nrates,
                                  self._nctx[2, 0], out)
            return out
        return -self.mean_motion ** 2 * ref[:3] - relative_acceleration(self.chief, ref[:3], ref[3:])

    # --- the reference model along the predicted chief (discrete design) -------------------
    def reference_context(self) -> np.ndarray:
        """The chief's Xu–Wang parameters [r, v_x, h, Ω, i, θ] of the current context."""
        return np.array(self.chief, dtype=float)

    def reference_dynamics(self, t_s: float, z: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """A(0), B, u_ff on the PCO reference at t with the chief ``z``, and ż = the chief's
        Xu–Wang rates (point mass + J2): what the design integrates over each update interval.
        The plant's own context is restored afterwards."""
        with self.held_context(t_s, z):
            a, u_ff = self.A(np.zeros(6)), self.feedforward()
        return a, _B, u_ff, chief_rates(z)

    @contextmanager
    def held_context(self, t_s: float, z: np.ndarray | None):
        """The model at time ``t_s`` (s) with the chief ``z`` (Xu–Wang parameters); the plant's
        own context (the last frame's) is restored on exit."""
        saved = (np.array(self.chief), self.t_s)
        try:
            if z is not None:
                self._set_context(np.asarray(z, dtype=float), float(t_s))
            yield
        finally:
            self._set_context(*saved)

    # --- the SDC model ------------------------------------------------------------------
    def _set_context(self, chief: np.ndarray, t_s: float) -> None:
        """Everything A(e) and f(e) need that depends on the chief and t, not on e: computed once
        per cycle (by :meth:`prepare`), not once per call."""
        self._unpack()
        self.chief, self.t_s = chief, t_s
        self._ff_ready = False
        if self.model_kernel == "numba":
            self._nrates = j2_native.context(chief, t_s, *self._pco, self._nctx, self._nref)
            self._ref = self._nref.copy()
            return
        self._ref = self.reference(t_s)
        omega, alpha = frame_rates(chief)
        wx = cross_matrix(omega)
        self._ctx = (-cross_matrix(alpha) - wx @ wx, wx, lvlh_polar_axis(chief[4], chief[5]),
                     np.array([chief[0], 0.0, 0.0]) + self._ref[:3])

    def _context(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(K, [ω×], polar axis in LVLH, P_d) for the current chief and t."""
        return self._ctx

    def _gamma(self, e_rho: np.ndarray, zax: np.ndarray, p_d: np.ndarray) -> np.ndarray:
        if self.p["rank_one"] != 0.0:
            n2 = float(e_rho @ e_rho)
            if n2 == 0.0:
                return gravity_gradient(p_d, zax)
            dg = gravity(p_d + e_rho, zax) - gravity(p_d, zax)
            return np.outer(dg, e_rho) / n2
        return mean_gravity_gradient(p_d, e_rho, zax, _GL_S, _GL_W)

    def f(self, x: np.ndarray) -> np.ndarray:
        if self.model_kernel == "numba":
            out = np.empty(6)
            j2_native.f_value(np.asarray(x, dtype=float), self._nctx, out)
            return out
        k, wx, zax, p_d = self._context()
        e_rho, e_v = x[:3], x[3:]
        out = np.empty(6)
        out[:3] = e_v
        out[3:] = k @ e_rho - 2.0 * wx @ e_v + gravity(p_d + e_rho, zax) - gravity(p_d, zax)
        return out

    def A(self, x: np.ndarray) -> np.ndarray:
        if self.model_kernel == "numba":
            out = np.empty((6, 6))
            j2_native.a_matrix(np.asarray(x, dtype=float), self._nctx, self.p["rank_one"] != 0.0,
                               _GL_S, _GL_W, out)
            return out
        k, wx, zax, p_d = self._context()
        a = np.zeros((6, 6))
        a[0:3, 3:6] = np.eye(3)
        a[3:6, 0:3] = k + self._gamma(np.asarray(x[:3], dtype=float), zax, p_d)
        a[3:6, 3:6] = -2.0 * wx
        return a

    def B(self, x: np.ndarray) -> np.ndarray:
        return _B


#: what the compiled prepare computes in place of Python methods (fsw/capabilities.py)
_PREPARE = Mirrors(J2Tracking, ("native_sdc", "prepare", "feedforward"), "the compiled prepare")

"""The formation truth's dynamics compiled (numba): chief and deputy in ECI under point mass +
J2, the deputy's LVLH command rotated to ECI at every derivative, and the tracking cost
integrand, for a whole flight cycle of RK4 steps in one call, without allocating per stage.

The same equations as the readable path (:class:`sim.truth.formation.FormationTruth` with
``truth_kernel = "numpy"``: :func:`fsw.orbital.gravity`, :func:`sim.truth.orbit_frames.
lvlh_basis`, :func:`~sim.truth.orbit_frames.relative_lvlh`), written out in scalars; the two
agree to rounding (tests/test_j2formation.py). Units: km, s, km/s, km/s².

State y (14): [R_c, V_c, R_d, V_d, ½∫eᵀQe dt, ½∫uᵀRu dt].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from fsw.orbital_native import gravity as _gravity


@njit(cache=True)
def _lvlh(y, c):
    """Rows of the chief's LVLH frame (x̂ radial, ŷ along-track, ẑ normal) into ``c`` (3, 3);
    returns (|r|, |h|)."""
    rx, ry, rz, vx, vy, vz = y[0], y[1], y[2], y[3], y[4], y[5]
    r = math.sqrt(rx * rx + ry * ry + rz * rz)
    hx, hy, hz = ry * vz - rz * vy, rz * vx - rx * vz, rx * vy - ry * vx
    h = math.sqrt(hx * hx + hy * hy + hz * hz)
    c[0, 0], c[0, 1], c[0, 2] = rx / r, ry / r, rz / r
    c[2, 0], c[2, 1], c[2, 2] = hx / h, hy / h, hz / h
    c[1, 0] = c[2, 1] * c[0, 2] - c[2, 2] * c[0, 1]
    c[1, 1] = c[2, 2] * c[0, 0] - c[2, 0] * c[0, 2]
    c[1, 2] = c[2, 0] * c[0, 1] - c[2, 1] * c[0, 0]
    return r, h


@njit(cache=True)
def relative_state(y, out):
    """The deputy's [ρ, ρ̇] (km, km/s) in the chief's LVLH frame into ``out`` (6), with ω_x
    from the chief's J2 acceleration (as :func:`sim.truth.orbit_frames.relative_lvlh`)."""
    c = np.empty((3, 3))
    r, h = _lvlh(y, c)
    ax, ay, az = _gravity(y[0], y[1], y[2], 0.0, 0.0, 1.0)
    _relative_in_frame(y, c, r, h, ax, ay, az, out)


@njit(cache=True)
def _relative_in_frame(y, c, r, h, ax, ay, az, out):
    """:func:`relative_state` given the chief's frame ``c`` and (|r|, |h|) from :func:`_lvlh`
    and its gravity (ax, ay, az) at the same ``y`` (a derivative has them already: no second
    frame or gravity, no allocation)."""
    wx = r * (ax * c[2, 0] + ay * c[2, 1] + az * c[2, 2]) / h
    wz = h / (r * r)
    dr = (y[6] - y[0], y[7] - y[1], y[8] - y[2])
    dv = (y[9] - y[3], y[10] - y[4], y[11] - y[5])
    for i in range(3):
        out[i] = c[i, 0] * dr[0] + c[i, 1] * dr[1] + c[i, 2] * dr[2]
    for i in range(3):
        out[3 + i] = c[i, 0] * dv[0] + c[i, 1] * dv[1] + c[i, 2] * dv[2]
    # ρ̇ = C (V_d − V_c) − ω × ρ, ω = [wx, 0, wz]
    rho0, rho1, rho2 = out[0], out[1], out[2]
    out[3] -= 0.0 * rho2 - wz * rho1
    out[4] -= wz * rho0 - wx * rho2
    out[5] -= wx * rho1 - 0.0 * rho0


@njit(cache=True)
def pco_reference(t_s, rd, n, phi, out):
    """The PCO reference [ρ_d, ρ̇_d] at t (as :meth:`fsw.plants.j2_formation.J2Tracking.
    reference`) into ``out`` (6)."""
    psi = n * t_s + phi
    s, c = math.sin(psi), math.cos(psi)
    out[0], out[1], out[2] = 0.5 * rd * s, rd * c, rd * s
    out[3], out[4], out[5] = 0.5 * rd * n * c, -rd * n * s, rd * n * c


@njit(cache=True)
def _deriv(y, u, q, half_uru, t_s, rd, n, phi, out, c, e, ref):
    r, h = _lvlh(y, c)
    out[0], out[1], out[2] = y[3], y[4], y[5]
    gx, gy, gz = _gravity(y[0], y[1], y[2], 0.0, 0.0, 1.0)
    out[3], out[4], out[5] = gx, gy, gz
    out[6], out[7], out[8] = y[9], y[10], y[11]
    dx, dy, dz = _gravity(y[6], y[7], y[8], 0.0, 0.0, 1.0)
    out[9] = dx + (c[0, 0] * u[0] + c[1, 0] * u[1] + c[2, 0] * u[2])
    out[10] = dy + (c[0, 1] * u[0] + c[1, 1] * u[1] + c[2, 1] * u[2])
    out[11] = dz + (c[0, 2] * u[0] + c[1, 2] * u[1] + c[2, 2] * u[2])
    _relative_in_frame(y, c, r, h, gx, gy, gz, e)
    pco_reference(t_s, rd, n, phi, ref)
    for i in range(6):
        e[i] -= ref[i]
    acc = 0.0
    for i in range(6):
        row = 0.0
        for j in range(6):
            row += q[i, j] * e[j]
        acc += e[i] * row
    out[12] = 0.5 * acc
    out[13] = half_uru


@njit(cache=True)
def formation_cycle(y, u, q, half_uru, t0_s, h, substeps, rd, n, phi):
    """``substeps`` RK4 steps of size h (s) from t0 (s) with the LVLH command u (km/s²) held,
    the state ``y`` (14) advanced in place (no array is returned, so none is boxed)."""
    k1, k2, k3, k4 = np.empty(14), np.empty(14), np.empty(14), np.empty(14)
    tmp = np.empty(14)
    c, e, ref = np.empty((3, 3)), np.empty(6), np.empty(6)
    for i in range(substeps):
        t = t0_s + i * h
        _deriv(y, u, q, half_uru, t, rd, n, phi, k1, c, e, ref)
        for j in range(14):
            tmp[j] = y[j] + (0.5 * h) * k1[j]
        _deriv(tmp, u, q, half_uru, t + 0.5 * h, rd, n, phi, k2, c, e, ref)
        for j in range(14):
            tmp[j] = y[j] + (0.5 * h) * k2[j]
        _deriv(tmp, u, q, half_uru, t + 0.5 * h, rd, n, phi, k3, c, e, ref)
        for j in range(14):
            tmp[j] = y[j] + h * k3[j]
        _deriv(tmp, u, q, half_uru, t + h, rd, n, phi, k4, c, e, ref)
        for j in range(14):
            y[j] = y[j] + (h / 6.0) * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


@njit(cache=True)
def measurement(y, out):
    """[ρ, ρ̇, chief r, v_x, h, Ω, i, θ] into ``out`` (12), as the readable path's
    ``relative_lvlh`` and :func:`sim.truth.orbit_frames.chief_parameters`."""
    relative_state(y, out[:6])
    rx, ry, rz, vx, vy, vz = y[0], y[1], y[2], y[3], y[4], y[5]
    r = math.sqrt(rx * rx + ry * ry + rz * rz)
    hx, hy, hz = ry * vz - rz * vy, rz * vx - rx * vz, rx * vy - ry * vx
    h = math.sqrt(hx * hx + hy * hy + hz * hz)
    incl = math.acos(hz / h)
    raan = math.atan2(hx, -hy)
    theta = math.atan2(rz / math.sin(incl), rx * math.cos(raan) + ry * math.sin(raan))
    out[6], out[7], out[8] = r, (rx * vx + ry * vy + rz * vz) / r, h
    out[9], out[10], out[11] = raan, incl, theta

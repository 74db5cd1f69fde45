"""Orbital mechanics shared by the flight model and the truth (docs/j2formation.md): constants, the
point-mass + J2 gravity and its gradient, and the Xu–Wang frame rates of a chief orbit.

Units: km, s, km/s, km/s². Frames: ECI (Earth-centred inertial, Z along the Earth's axis) and
LVLH of the chief (x radial, y along-track, z orbit normal).
"""

from __future__ import annotations

import math

import numpy as np

MU_KM3_S2 = 398600.4418          #: Earth's gravitational parameter μ, km³/s²
RE_KM = 6378.137                 #: Earth's equatorial radius R_e, km
J2 = 1.08262668e-3               #: second zonal harmonic
K_J2 = 1.5 * J2 * MU_KM3_S2 * RE_KM**2   #: k_J2 = (3/2) J2 μ R_e², km⁵/s²


def gravity(p: np.ndarray, z_axis: np.ndarray) -> np.ndarray:
    """Point-mass + J2 acceleration (km/s²) at position ``p`` (km), in any frame whose Earth
    polar axis is the unit vector ``z_axis`` (ECI: [0, 0, 1]; LVLH: [sin i sin θ, sin i cos θ,
    cos i])."""
    r2 = float(p @ p)
    r = math.sqrt(r2)
    z = float(p @ z_axis)
    return (-MU_KM3_S2 / (r2 * r)) * p - (K_J2 / r2**2 / r) * ((1.0 - 5.0 * z * z / r2) * p
                                                                + 2.0 * z * z_axis)


def gravity_gradient(p: np.ndarray, z_axis: np.ndarray) -> np.ndarray:
    """∂ gravity / ∂p (1/s²), the 3×3 Jacobian of :func:`gravity`."""
    r2 = float(p @ p)
    r = math.sqrt(r2)
    z = float(p @ z_axis)
    eye = np.eye(3)
    ppt = np.outer(p, p)
    r5, r7, r9 = r2 * r2 * r, r2**3 * r, r2**4 * r
    point = (-MU_KM3_S2 / (r2 * r)) * (eye - 3.0 * ppt / r2)
    j2 = (eye / r5 - 5.0 * ppt / r7
          - 5.0 * (z * z / r7 * eye + 2.0 * z / r7 * np.outer(p, z_axis) - 7.0 * z * z / r9 * ppt)
          + 2.0 * (np.outer(z_axis, z_axis) / r5 - 5.0 * z / r7 * np.outer(z_axis, p)))
    return point - K_J2 * j2


def mean_gravity_gradient(p0: np.ndarray, dp: np.ndarray, z_axis: np.ndarray, nodes: np.ndarray,
                          weights: np.ndarray) -> np.ndarray:
    """Σ_k w_k ∂g/∂p (p0 + s_k dp): the gradient averaged along a segment by a quadrature rule
    (nodes s_k in [0, 1], weights w_k summing to 1), all nodes evaluated at once (vectorized
    :func:`gravity_gradient`)."""
    p = p0[None, :] + nodes[:, None] * dp[None, :]            # (k, 3)
    r2 = np.einsum("ki,ki->k", p, p)
    r = np.sqrt(r2)
    z = p @ z_axis
    eye = np.eye(3)[None]
    ppt = p[:, :, None] * p[:, None, :]
    pz = p[:, :, None] * z_axis[None, None, :]
    zp = z_axis[None, :, None] * p[:, None, :]
    zz = np.outer(z_axis, z_axis)[None]
    r5, r7, r9 = (r2 * r2 * r)[:, None, None], (r2**3 * r)[:, None, None], (r2**4 * r)[:, None, None]
    zc = z[:, None, None]
    point = (-MU_KM3_S2 / (r2 * r))[:, None, None] * (eye - 3.0 * ppt / r2[:, None, None])
    j2 = (eye / r5 - 5.0 * ppt / r7
          - 5.0 * (zc * zc / r7 * eye + 2.0 * zc / r7 * pz - 7.0 * zc * zc / r9 * ppt)
          + 2.0 * (zz / r5 - 5.0 * zc / r7 * zp))
    return np.einsum("k,kij->ij", weights, point - K_J2 * j2)


def lvlh_polar_axis(incl: float, theta: float) -> np.ndarray:
    """The Earth's polar axis (ECI Z) in the chief's LVLH frame: [sin i sin θ, sin i cos θ, cos i]."""
    si = math.sin(incl)
    return np.array([si * math.sin(theta), si * math.cos(theta), math.cos(incl)])


def frame_rates(chief: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """LVLH angular velocity ω and acceleration α (rad/s, rad/s²) from the chief's
    [r km, v_x km/s, h km²/s, Ω rad, i rad, θ rad] (Xu–Wang, docs/j2formation.md)."""
    r, vx, h, _raan, incl, theta = (float(c) for c in chief)
    k = K_J2
    s2i = math.sin(2.0 * incl)
    si, ci = math.sin(incl), math.cos(incl)
    st, ct = math.sin(theta), math.cos(theta)
    wx = -k * s2i * st / (h * r**3)
    wz = h / r**2
    ax = (-k * s2i * ct / r**5 + 3.0 * vx * k * s2i * st / (r**4 * h)
          - 8.0 * k * k * si**3 * ci * st * st * ct / (r**6 * h * h))
    az = -2.0 * h * vx / r**3 - k * si * si * math.sin(2.0 * theta) / r**5
    return np.array([wx, 0.0, wz]), np.array([ax, 0.0, az])


def chief_rates(chief: np.ndarray) -> np.ndarray:
    """Time derivative of the chief's [r, v_x, h, Ω, i, θ] under point mass + J2 (Xu–Wang)."""
    r, vx, h, _raan, incl, theta = (float(c) for c in chief)
    k = K_J2
    si, ci = math.sin(incl), math.cos(incl)
    st = math.sin(theta)
    return np.array([
        vx,
        -MU_KM3_S2 / r**2 + h * h / r**3 - (k / r**4) * (1.0 - 3.0 * si * si * st * st),
        -k * si * si * math.sin(2.0 * theta) / r**3,
        -2.0 * k * ci * st * st / (h * r**3),
        -k * math.sin(2.0 * incl) * math.sin(2.0 * theta) / (2.0 * h * r**3),
        h / r**2 + 2.0 * k * ci * ci * st * st / (h * r**3),
    ])


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b of two 3-vectors: the same products and differences as ``np.cross`` (the same
    bits), without its general-axis machinery, which the flight path would pay at every call."""
    a0, a1, a2 = a[0], a[1], a[2]
    b0, b1, b2 = b[0], b[1], b[2]
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def cross_matrix(w: np.ndarray) -> np.ndarray:
    """[w×], the matrix with [w×] v = w × v."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def relative_acceleration(chief: np.ndarray, rho: np.ndarray, rho_dot: np.ndarray) -> np.ndarray:
    """Xu–Wang relative acceleration of the deputy in LVLH (km/s², no control):
    −2ω×ρ̇ − α×ρ − ω×(ω×ρ) + g(r x̂ + ρ) − g(r x̂)."""
    omega, alpha = frame_rates(chief)
    zax = lvlh_polar_axis(chief[4], chief[5])
    rc = np.array([chief[0], 0.0, 0.0])
    kin = -2.0 * cross(omega, rho_dot) - cross(alpha, rho) - cross(omega, cross(omega, rho))
    return kin + gravity(rc + rho, zax) - gravity(rc, zax)

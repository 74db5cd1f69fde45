"""Truth-side orbital conversions (docs/j2formation.md): classical elements to ECI, ECI to the chief's
LVLH relative state, and the chief's Xu–Wang parameters from its ECI state. km, km/s, rad."""

from __future__ import annotations

import math

import numpy as np

from fsw.orbital import MU_KM3_S2, cross


def elements_to_eci(a_km: float, e: float, incl: float, raan: float, argp: float,
                    true_anom: float) -> tuple[np.ndarray, np.ndarray]:
    """Position (km) and velocity (km/s) in ECI from classical elements (angles in rad)."""
    p = a_km * (1.0 - e * e)
    r = p / (1.0 + e * math.cos(true_anom))
    th = argp + true_anom
    co, so = math.cos(raan), math.sin(raan)
    ci, si = math.cos(incl), math.sin(incl)
    ct, st = math.cos(th), math.sin(th)
    ce, se = math.cos(argp), math.sin(argp)
    pos = r * np.array([co * ct - so * st * ci, so * ct + co * st * ci, st * si])
    vel = -math.sqrt(MU_KM3_S2 / p) * np.array([
        co * (st + e * se) + so * (ct + e * ce) * ci,
        so * (st + e * se) - co * (ct + e * ce) * ci,
        -(ct + e * ce) * si])
    return pos, vel


def lvlh_basis(r_c: np.ndarray, v_c: np.ndarray) -> np.ndarray:
    """Rows x̂ (radial), ŷ (along-track), ẑ (orbit normal) of the chief's LVLH frame, in ECI."""
    x = r_c / np.linalg.norm(r_c)
    h = cross(r_c, v_c)
    z = h / np.linalg.norm(h)
    return np.vstack([x, cross(z, x), z])


def chief_parameters(r_c: np.ndarray, v_c: np.ndarray) -> np.ndarray:
    """The chief's [r, v_x, h, Ω, i, θ] (km, km/s, km²/s, rad, rad, rad) from its ECI state."""
    r = float(np.linalg.norm(r_c))
    h_vec = cross(r_c, v_c)
    h = float(np.linalg.norm(h_vec))
    incl = math.acos(h_vec[2] / h)
    raan = math.atan2(h_vec[0], -h_vec[1])
    theta = math.atan2(r_c[2] / math.sin(incl), r_c[0] * math.cos(raan) + r_c[1] * math.sin(raan))
    return np.array([r, float(r_c @ v_c) / r, h, raan, incl, theta])


def relative_lvlh(r_c: np.ndarray, v_c: np.ndarray, a_c: np.ndarray, r_d: np.ndarray,
                  v_d: np.ndarray) -> np.ndarray:
    """Deputy relative state [ρ, ρ̇] (km, km/s) in the chief's LVLH frame.

    ρ = C (R_d − R_c); ρ̇ = C (V_d − V_c) − ω × ρ with ω = [r (a_c·ẑ)/h, 0, h/r²] (ω_x kept:
    dropping it costs ~1 cm/s). ``a_c`` is the chief's ECI acceleration (km/s²)."""
    c = lvlh_basis(r_c, v_c)
    r = float(np.linalg.norm(r_c))
    h = float(np.linalg.norm(cross(r_c, v_c)))
    omega = np.array([r * float(a_c @ c[2]) / h, 0.0, h / r**2])
    rho = c @ (r_d - r_c)
    rho_dot = c @ (v_d - v_c) - cross(omega, rho)
    return np.concatenate([rho, rho_dot])


def lvlh_change_to_eci(r_c: np.ndarray, v_c: np.ndarray, a_c: np.ndarray, d_rho: np.ndarray,
                       d_rho_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The deputy's ECI change (ΔR_d km, ΔV_d km/s) that moves its LVLH relative state
    (:func:`relative_lvlh`) by [Δρ, Δρ̇] with the chief held: ΔR_d = Cᵀ Δρ,
    ΔV_d = Cᵀ (Δρ̇ + ω × Δρ)."""
    c = lvlh_basis(r_c, v_c)
    r = float(np.linalg.norm(r_c))
    h = float(np.linalg.norm(cross(r_c, v_c)))
    omega = np.array([r * float(a_c @ c[2]) / h, 0.0, h / r**2])
    return c.T @ d_rho, c.T @ (d_rho_dot + cross(omega, d_rho))

"""Compiled (numba) point-mass + J2 gravity, shared by the compiled truth
(sim/truth/formation_native.py) and the compiled flight model (fsw/plants/j2_native.py), as
:func:`fsw.orbital.gravity` is shared by their readable paths. km, s, km/s²."""

from __future__ import annotations

import math

from numba import njit

from fsw.orbital import K_J2, MU_KM3_S2


@njit(cache=True)
def gravity(p0, p1, p2, z0, z1, z2):
    """Point-mass + J2 acceleration at p in a frame whose polar axis is the unit vector z, as
    a tuple (:func:`fsw.orbital.gravity` in scalars)."""
    r2 = p0 * p0 + p1 * p1 + p2 * p2
    r = math.sqrt(r2)
    z = p0 * z0 + p1 * z1 + p2 * z2
    c = -MU_KM3_S2 / (r2 * r)
    d = K_J2 / (r2 * r2) / r
    e = 1.0 - 5.0 * z * z / r2
    return (c * p0 - d * (e * p0 + 2.0 * z * z0), c * p1 - d * (e * p1 + 2.0 * z * z1),
            c * p2 - d * (e * p2 + 2.0 * z * z2))

"""The J2 tracking flight model compiled (numba): the per-cycle context, A(e), f(e) and the
feed-forward of :class:`fsw.plants.j2_formation.J2Tracking`, written out in scalars without
allocation. The same equations as the readable numpy methods (``model_kernel = "numpy"``); the
two agree to rounding (tests/test_j2formation.py). Units: km, s, km/s, km/s².

``ctx`` (a (4, 3, 3) array) holds, per cycle: K = −[α×] − [ω×]², [ω×], and in its last two
slabs the polar axis in LVLH (row 0 of ``ctx[2]``) and P_d = r x̂ + ρ_d (row 0 of ``ctx[3]``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import carray, cfunc, njit

from fsw.native.sdc import PREPARE_SIGNATURE, SIGNATURE
from fsw.orbital import K_J2, MU_KM3_S2
from fsw.orbital_native import gravity as _gravity

#: the mean gravity gradient's 8-point Gauss–Legendre nodes on [0, 1], and weights
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(8)
GL_S = 0.5 * (_GL_NODES + 1.0)
GL_W = 0.5 * _GL_WEIGHTS


@njit(cache=True)
def _gradient_into(p, zax, weight, out):
    """out += weight · ∂g/∂p at p (the Jacobian of :func:`_gravity`; ``p`` a 3-vector or a
    3-tuple, ``out`` a (3, 3) array or view)."""
    r2 = p[0] * p[0] + p[1] * p[1] + p[2] * p[2]
    r = math.sqrt(r2)
    z = p[0] * zax[0] + p[1] * zax[1] + p[2] * zax[2]
    r5, r7, r9 = r2 * r2 * r, r2 ** 3 * r, r2 ** 4 * r
    c = -MU_KM3_S2 / (r2 * r)
    for i in range(3):
        for j in range(3):
            eye = 1.0 if i == j else 0.0
            ppt = p[i] * p[j]
            point = c * (eye - 3.0 * ppt / r2)
            j2 = (eye / r5 - 5.0 * ppt / r7
                  - 5.0 * (z * z / r7 * eye + 2.0 * z / r7 * p[i] * zax[j]
                           - 7.0 * z * z / r9 * ppt)
                  + 2.0 * (zax[i] * zax[j] / r5 - 5.0 * z / r7 * zax[i] * p[j]))
            out[i, j] += weight * (point - K_J2 * j2)


@njit(cache=True)
def context(chief, t_s, rd, n, phi, ctx, ref):
    """The per-cycle context of A(e) (module docstring) into ``ctx`` and the PCO reference
    [ρ_d, ρ̇_d] at t into ``ref``, from the chief's [r, v_x, h, Ω, i, θ]."""
    r, vx, h, incl, theta = chief[0], chief[1], chief[2], chief[4], chief[5]
    psi = n * t_s + phi
    s, c = math.sin(psi), math.cos(psi)
    ref[0], ref[1], ref[2] = 0.5 * rd * s, rd * c, rd * s
    ref[3], ref[4], ref[5] = 0.5 * rd * n * c, -rd * n * s, rd * n * c
    k = K_J2
    s2i = math.sin(2.0 * incl)
    si, ci = math.sin(incl), math.cos(incl)
    st, ct = math.sin(theta), math.cos(theta)
    wx = -k * s2i * st / (h * r ** 3)
    wz = h / r ** 2
    ax = (-k * s2i * ct / r ** 5 + 3.0 * vx * k * s2i * st / (r ** 4 * h)
          - 8.0 * k * k * si ** 3 * ci * st * st * ct / (r ** 6 * h * h))
    az = -2.0 * h * vx / r ** 3 - k * si * si * math.sin(2.0 * theta) / r ** 5
    w = ctx[1]
    w[0, 0], w[0, 1], w[0, 2] = 0.0, -wz, 0.0
    w[1, 0], w[1, 1], w[1, 2] = wz, 0.0, -wx
    w[2, 0], w[2, 1], w[2, 2] = 0.0, wx, 0.0
    kk = ctx[0]
    a = ((0.0, -az, 0.0), (az, 0.0, -ax), (0.0, ax, 0.0))     # [α×], α = [ax, 0, az]
    for i in range(3):
        for j in range(3):
            ww = 0.0
            for m in range(3):
                ww += w[i, m] * w[m, j]
            kk[i, j] = -a[i][j] - ww
    ctx[2, 0, 0], ctx[2, 0, 1], ctx[2, 0, 2] = si * math.sin(theta), si * math.cos(theta), ci
    ctx[3, 0, 0], ctx[3, 0, 1], ctx[3, 0, 2] = r + ref[0], ref[1], ref[2]
    return ax, az, wx, wz


@njit(cache=True)
def a_matrix(e, ctx, rank_one, gl_s, gl_w, out):
    """A(e) (6, 6) into ``out``: [[0, I], [K + Γ(e_ρ), −2[ω×]]] (Γ: 8-point Gauss–Legendre mean
    gradient, or the seed's rank-one form when ``rank_one``), without allocating."""
    zax, p_d = ctx[2, 0], ctx[3, 0]
    out[:, :] = 0.0
    gamma = out[3:6, 0:3]            # Γ(e_ρ) is summed in place, then K is added to it
    if rank_one:
        n2 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
        if n2 == 0.0:
            _gradient_into(p_d, zax, 1.0, gamma)
        else:
            g1 = _gravity(p_d[0] + e[0], p_d[1] + e[1], p_d[2] + e[2], zax[0], zax[1], zax[2])
            g0 = _gravity(p_d[0], p_d[1], p_d[2], zax[0], zax[1], zax[2])
            for i in range(3):
                for j in range(3):
                    gamma[i, j] = (g1[i] - g0[i]) * e[j] / n2
    else:
        for q in range(gl_s.shape[0]):
            s = gl_s[q]
            p = (p_d[0] + s * e[0], p_d[1] + s * e[1], p_d[2] + s * e[2])
            _gradient_into(p, zax, gl_w[q], gamma)
    for i in range(3):
        out[i, 3 + i] = 1.0
        for j in range(3):
            out[3 + i, j] = ctx[0, i, j] + gamma[i, j]
            out[3 + i, 3 + j] = -2.0 * ctx[1, i, j]


@njit(cache=True)
def f_value(e, ctx, out):
    """f(e) (6) into ``out``: [e_v, K e_ρ − 2[ω×] e_v + g(P_d + e_ρ) − g(P_d)]."""
    zax, p_d = ctx[2, 0], ctx[3, 0]
    g1 = _gravity(p_d[0] + e[0], p_d[1] + e[1], p_d[2] + e[2], zax[0], zax[1], zax[2])
    g0 = _gravity(p_d[0], p_d[1], p_d[2], zax[0], zax[1], zax[2])
    for i in range(3):
        out[i] = e[3 + i]
        acc = 0.0
        for j in range(3):
            acc += ctx[0, i, j] * e[j] - 2.0 * ctx[1, i, j] * e[3 + j]
        out[3 + i] = acc + g1[i] - g0[i]


@njit(cache=True)
def feedforward(chief_r, ref, n, ax, az, wx, wz, zax, out):
    """u_ff = −n² ρ_d − a_XW(ρ_d, ρ̇_d) (3) into ``out`` (the PCO's ρ̈_d = −n² ρ_d)."""
    rho0, rho1, rho2 = ref[0], ref[1], ref[2]
    v0, v1, v2 = ref[3], ref[4], ref[5]
    # ω = [wx, 0, wz], α = [ax, 0, az]
    c1 = (0.0 * v2 - wz * v1, wz * v0 - wx * v2, wx * v1 - 0.0 * v0)          # ω × ρ̇
    c2 = (0.0 * rho2 - az * rho1, az * rho0 - ax * rho2, ax * rho1 - 0.0 * rho0)  # α × ρ
    w1 = (0.0 * rho2 - wz * rho1, wz * rho0 - wx * rho2, wx * rho1 - 0.0 * rho0)  # ω × ρ
    c3 = (0.0 * w1[2] - wz * w1[1], wz * w1[0] - wx * w1[2], wx * w1[1] - 0.0 * w1[0])
    g1 = _gravity(chief_r + rho0, rho1, rho2, zax[0], zax[1], zax[2])
    g0 = _gravity(chief_r, 0.0, 0.0, zax[0], zax[1], zax[2])
    rho = (rho0, rho1, rho2)
    for i in range(3):
        kin = -2.0 * c1[i] - c2[i] - c3[i]
        out[i] = -n * n * rho[i] - (kin + g1[i] - g0[i])


@njit(cache=True)
def flight_cycle(measured, t_s, rd, n, phi, ctx, ref, chief, e, u_ff):
    """One flight cycle's model from a 12-value measurement, in one call: the chief's
    [r, v_x, h, Ω, i, θ] (``measured[6:12]``) into ``chief``, the context and the reference
    (:func:`context`), the tracking error e = ``measured[:6]`` − ref into ``e`` and the
    feed-forward (:func:`feedforward`) into ``u_ff``; returns the frame rates (ax, az, wx, wz).
    The same arithmetic as those calls made one by one."""
    for i in range(6):
        chief[i] = measured[6 + i]
    ax, az, wx, wz = context(chief, t_s, rd, n, phi, ctx, ref)
    for i in range(6):
        e[i] = measured[i] - ref[i]
    feedforward(chief[0], ref, n, ax, az, wx, wz, ctx[2, 0], u_ff)
    return ax, az, wx, wz


# --- A(e) and B as C-callable functions (fsw.native.sdc): ctx is the (4, 3, 3) context flat ---


@cfunc(SIGNATURE, cache=True)
def a_native_mean(xp, cp, op):
    """A(e) with the 8-point mean gravity gradient, into ``op`` (6, 6)."""
    a_matrix(carray(xp, (6,)), carray(cp, (4, 3, 3)), False, GL_S, GL_W, carray(op, (6, 6)))


@cfunc(SIGNATURE, cache=True)
def a_native_rank_one(xp, cp, op):
    """A(e) with the seed's rank-one gravity term, into ``op`` (6, 6)."""
    a_matrix(carray(xp, (6,)), carray(cp, (4, 3, 3)), True, GL_S, GL_W, carray(op, (6, 6)))


#: what :func:`prepare_native` writes: e (6), u_ff (3), the reference (6), the chief (6), the
#: frame rates ax, az, wx, wz (4)
PREPARED_SIZE = 25
#: the measured values :func:`prepare_native` reads: [ρ, ρ̇, chief r, v_x, h, Ω, i, θ]
MEASURED_SIZE = 12


@cfunc(PREPARE_SIGNATURE, cache=True)
def prepare_native(mp, t_s, pp, cp, op):
    """:func:`flight_cycle` as a C-callable function (:class:`fsw.native.sdc.NativePrepare`):
    the 12-value measurement at ``mp``, t (s), the PCO's (r_d, n, φ_d) at ``pp``, the context
    at ``cp`` (updated), and ``op``: e, u_ff, the reference, the chief, the rates."""
    out = carray(op, (PREPARED_SIZE,))
    params = carray(pp, (3,))
    ax, az, wx, wz = flight_cycle(carray(mp, (MEASURED_SIZE,)), t_s, params[0], params[1], params[2],
                                  carray(cp, (4, 3, 3)), out[9:15], out[15:21], out[0:6],
                                  out[6:9])
    out[21], out[22], out[23], out[24] = ax, az, wx, wz

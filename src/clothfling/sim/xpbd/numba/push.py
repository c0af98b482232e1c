"""numba self-contact projection of the CPU cloth path: ``xpbd.contact.project_pairs``, per env.

Runs in every constraint iteration (64 per frame), so its cost is per pair: scalars only (no
per-call arrays), the plane gap before the barycentric divisions (half the pairs stop there), the
same float32 operations in the Warp kernel's order, so the positions stay bitwise equal. Pairs
differ per env, so it runs one env (lane) at a time.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from clothfling.sim.xpbd.numba.contact import BARY_EPS
from clothfling.sim.xpbd.numba.kernels import EPS_AREA, F0, F1, JIT, fmin

FLOOR_EPS = np.float32(1.0e-4)
INSIDE_PUSH = np.float32(-0.05)
"""``contact``'s grounded-particle band [m] and barycentric slack of a push."""


@njit(inline="always", **JIT)
def barycentric(p0, p1, p2, a0, a1, a2, b0, b1, b2, c0, c1, c2):
    """``xpbd.contact._barycentric`` of p on triangle abc; (-1, -1, -1) for a degenerate triangle."""
    v00, v01, v02 = b0 - a0, b1 - a1, b2 - a2
    v10, v11, v12 = c0 - a0, c1 - a1, c2 - a2
    v20, v21, v22 = p0 - a0, p1 - a1, p2 - a2
    d00 = v00 * v00 + v01 * v01 + v02 * v02
    d01 = v00 * v10 + v01 * v11 + v02 * v12
    d11 = v10 * v10 + v11 * v11 + v12 * v12
    d20 = v20 * v00 + v21 * v01 + v22 * v02
    d21 = v20 * v10 + v21 * v11 + v22 * v12
    den = d00 * d11 - d01 * d01
    if den < BARY_EPS:
        return -F1, -F1, -F1
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    return F1 - v - w, v, w


@njit(inline="always", **JIT)
def ground_weight(w, z, push_z, floor):
    """``xpbd.contact._ground_weight``: 0 if the push drives a grounded particle down."""
    return F0 if (z <= floor and push_z < F0) else w


@njit(inline="always", **JIT)
def moved(x, xp, v, dt, a, lan, k):
    """Axis ``a`` of particle k's move this substep, x - (x_pred - dt v) [m]."""
    return x[a, k, lan] - (xp[a, k, lan] - dt * v[a, k, lan])


@njit(inline="always", **JIT)
def slide_of(x, xp, v, dt, a, lan, ip, i0, i1, i2, b0, b1, b2):
    """Axis ``a`` of the substep's slide of particle ``ip`` against its contact point on (i0, i1, i2)."""
    d = moved(x, xp, v, dt, a, lan, ip)
    d = d - b0 * moved(x, xp, v, dt, a, lan, i0)
    d = d - b1 * moved(x, xp, v, dt, a, lan, i1)
    return d - b2 * moved(x, xp, v, dt, a, lan, i2)


@njit(inline="always", **JIT)
def pull(x, lan, k, wb, c0, c1, c2):
    """x[:, k, lan] -= wb c: a triangle vertex's share of the friction correction c."""
    x[0, k, lan] = x[0, k, lan] - wb * c0
    x[1, k, lan] = x[1, k, lan] - wb * c1
    x[2, k, lan] = x[2, k, lan] - wb * c2


@njit(inline="always", **JIT)
def layer_friction(x, w, xp, v, dt, lan, ip, i0, i1, i2, b0, b1, b2, n0, n1, n2, limit):
    """``xpbd.contact._layer_friction`` in lane ``lan``: cancel the relative slide up to ``limit`` [m]."""
    d0 = slide_of(x, xp, v, dt, 0, lan, ip, i0, i1, i2, b0, b1, b2)
    d1 = slide_of(x, xp, v, dt, 1, lan, ip, i0, i1, i2, b0, b1, b2)
    d2 = slide_of(x, xp, v, dt, 2, lan, ip, i0, i1, i2, b0, b1, b2)
    dn = d0 * n0 + d1 * n1 + d2 * n2
    t0, t1, t2 = d0 - dn * n0, d1 - dn * n1, d2 - dn * n2
    slide = np.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
    wi, w0, w1, w2 = w[ip, lan], w[i0, lan], w[i1, lan], w[i2, lan]
    denom = wi + b0 * b0 * w0 + b1 * b1 * w1 + b2 * b2 * w2
    if slide > EPS_AREA and denom > F0:
        s = -fmin(F1, limit / slide) / denom
        c0, c1, c2 = s * t0, s * t1, s * t2
        x[0, ip, lan] = x[0, ip, lan] + wi * c0
        x[1, ip, lan] = x[1, ip, lan] + wi * c1
        x[2, ip, lan] = x[2, ip, lan] + wi * c2
        pull(x, lan, i0, w0 * b0, c0, c1, c2)
        pull(x, lan, i1, w1 * b1, c0, c1, c2)
        pull(x, lan, i2, w2 * b2, c0, c1, c2)


@njit(**JIT)
def project_pairs(x, w, xp, v, lan, base, count, pp, ptri, pside, thickness, dt, mu):
    """``xpbd.contact.project_pairs`` for lane ``lan``: keep each particle >= thickness on its side.

    x, xp, v (3, N, LANES); w (N, LANES); pp (cap,), ptri (cap, 3) ids ``base`` + local, pside (cap,).
    """
    floor = thickness + FLOOR_EPS
    for m in range(count):
        ip, i0, i1, i2 = pp[m] - base, ptri[m, 0] - base, ptri[m, 1] - base, ptri[m, 2] - base
        p0, p1, p2 = x[0, ip, lan], x[1, ip, lan], x[2, ip, lan]
        a0, a1, a2 = x[0, i0, lan], x[1, i0, lan], x[2, i0, lan]
        b0, b1, b2 = x[0, i1, lan], x[1, i1, lan], x[2, i1, lan]
        c0, c1, c2 = x[0, i2, lan], x[1, i2, lan], x[2, i2, lan]
        e0, e1, e2 = b0 - a0, b1 - a1, b2 - a2
        g0, g1, g2 = c0 - a0, c1 - a1, c2 - a2
        n0, n1, n2 = e1 * g2 - e2 * g1, e2 * g0 - e0 * g2, e0 * g1 - e1 * g0
        n_len = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
        if not n_len > EPS_AREA:
            continue
        s = pside[m] / n_len
        n0, n1, n2 = s * n0, s * n1, s * n2
        gap = ((p0 - a0) * n0 + (p1 - a1) * n1 + (p2 - a2) * n2) - thickness
        if not gap < F0:  # about half the pairs: skip their two divisions
            continue
        u0, u1, u2 = barycentric(p0, p1, p2, a0, a1, a2, b0, b1, b2, c0, c1, c2)
        if not (u0 > INSIDE_PUSH and u1 > INSIDE_PUSH and u2 > INSIDE_PUSH):
            continue
        wp_ = ground_weight(w[ip, lan], p2, n2, floor)
        wa = ground_weight(w[i0, lan], a2, -n2, floor)
        wb = ground_weight(w[i1, lan], b2, -n2, floor)
        wc = ground_weight(w[i2, lan], c2, -n2, floor)
        denom = wp_ + u0 * u0 * wa + u1 * u1 * wb + u2 * u2 * wc
        if denom > F0:
            sc = -gap / denom
            sp, sa, sb, s_c = sc * wp_, sc * wa * u0, sc * wb * u1, sc * wc * u2
            x[0, ip, lan], x[1, ip, lan], x[2, ip, lan] = p0 + sp * n0, p1 + sp * n1, p2 + sp * n2
            x[0, i0, lan], x[1, i0, lan], x[2, i0, lan] = a0 - sa * n0, a1 - sa * n1, a2 - sa * n2
            x[0, i1, lan], x[1, i1, lan], x[2, i1, lan] = b0 - sb * n0, b1 - sb * n1, b2 - sb * n2
            x[0, i2, lan], x[1, i2, lan], x[2, i2, lan] = c0 - s_c * n0, c1 - s_c * n1, c2 - s_c * n2
        if mu > F0:
            layer_friction(x, w, xp, v, dt, lan, ip, i0, i1, i2, u0, u1, u2, n0, n1, n2, -gap * mu)

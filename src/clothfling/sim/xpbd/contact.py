"""Contact of the XPBD Warp paths: self-contact (point-triangle repulsion, so folded layers never pass
through each other) and the ground.

Two stages per control frame (why: a hash-grid search every substep would cost more than the whole
constraint solve on Warp's single CPU thread):

1. ``candidates_kernel`` (once per frame, one thread per env): every particle queries a
   ``wp.HashGrid`` of cell (quad) centres, built with the env index as the point group (envs never
   see each other), for cells whose centre lies within ``thickness + margin + 0.525 (dx + dy)`` (the
   farthest a point of a deformed quad can be from its centroid, ``formulas.CELL_SLACK``); each of the
   cell's two triangles closer than ``thickness + margin`` becomes a (particle, triangle) pair. Cells
   within two grid rings of the particle are skipped: in-plane neighbours are kept apart by the
   distance constraints. Each pair stores the side of the triangle the particle is on *now*.
2. ``project_pairs`` (every substep, inside the frame kernel): keep the particle at least
   ``thickness`` on its recorded side of the triangle plane (one-sided, so a layer cannot tunnel
   within the frame), an XPBD position correction shared by barycentric weights.

Pairs that approach faster than ``margin`` per frame are missed, so the margin bounds the relative
layer speed that is caught: 1.5 cm per 1/120 s is 1.8 m/s.
"""

from __future__ import annotations

from typing import Any

import warp as wp

from clothfling.sim.warp_funcs import query_radius

wp.set_module_options({"enable_backward": False})


@wp.func
def _tri_vertices(base: int, cols: int, cell: int, k: int) -> wp.vec3i:
    """Global vertex ids of triangle ``k`` (0/1) of grid cell ``cell`` (local i00), as in grid_triangles."""
    i00 = base + cell
    if k == 0:
        return wp.vec3i(i00, i00 + cols, i00 + cols + 1)
    return wp.vec3i(i00, i00 + cols + 1, i00 + 1)


@wp.func
def _barycentric(p: wp.vec3, a: wp.vec3, b: wp.vec3, c: wp.vec3) -> wp.vec3:
    """Barycentric coordinates of p's projection onto the plane of triangle abc."""
    v0 = b - a
    v1 = c - a
    v2 = p - a
    d00 = wp.dot(v0, v0)
    d01 = wp.dot(v0, v1)
    d11 = wp.dot(v1, v1)
    d20 = wp.dot(v2, v0)
    d21 = wp.dot(v2, v1)
    den = d00 * d11 - d01 * d01
    if den < 1.0e-20:
        return wp.vec3(-1.0)
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    return wp.vec3(1.0 - v - w, v, w)


@wp.func
def contact_side(x: wp.array(dtype=wp.vec3), p: wp.vec3, tri: wp.vec3i, reach: float) -> float:
    """The side (+1 / -1) of triangle ``tri`` (global indices) that ``p`` lies on, if within ``reach`` of
    its plane and inside it (10 % slack); 0 if it is no contact candidate. Shared by both pair searches."""
    side = 0.0
    a = x[tri[0]]
    nrm = wp.cross(x[tri[1]] - a, x[tri[2]] - a)
    n_len = wp.length(nrm)
    if n_len > 1.0e-12:
        h = wp.dot(p - a, nrm / n_len)
        bary = _barycentric(p, a, x[tri[1]], x[tri[2]])
        inside = bary[0] > -0.1 and bary[1] > -0.1 and bary[2] > -0.1
        if wp.abs(h) < reach and inside:
            side = wp.where(h >= 0.0, 1.0, -1.0)
    return side


@wp.kernel
def centres_kernel(
    x: wp.array(dtype=wp.vec3),
    rows_arr: wp.array(dtype=int),
    cols: int,
    n_max: int,
    centres: wp.array(dtype=wp.vec3),
):
    """Centre of every grid cell (quad) of env ``tid``, at ``e * n_max + r * cols + c`` (the i00 slot)."""
    e = wp.tid()
    base = e * n_max
    for r in range(rows_arr[e] - 1):
        for c in range(cols - 1):
            i = base + r * cols + c
            centres[i] = 0.25 * (x[i] + x[i + 1] + x[i + cols] + x[i + cols + 1])


@wp.kernel
def candidates_kernel(
    grid: wp.uint64,
    x: wp.array(dtype=wp.vec3),
    rows_arr: wp.array(dtype=int),
    rest: wp.array(dtype=wp.vec2),
    flags: wp.array(dtype=int),
    cols: int,
    n_max: int,
    cap: int,
    reach: float,
    pair_p: wp.array(dtype=int),
    pair_tri: wp.array(dtype=wp.vec3i),
    pair_side: wp.array(dtype=float),
    count: wp.array(dtype=int),
    overflow: wp.array(dtype=int),
    env0: int,
):
    """(Re)build env ``env0 + tid``'s list of (particle, triangle, side) pairs within ``reach`` [m]."""
    e = env0 + wp.tid()
    count[e] = 0
    if flags[e] != 0:
        return
    base = e * n_max
    rows = rows_arr[e]
    dx = rest[e][0]
    dy = rest[e][1]
    radius = query_radius(reach, dx, dy)  # formulas.CELL_SLACK
    m = wp.int32(0)
    lost = wp.int32(0)
    for k in range(rows * cols):
        p = x[base + k]
        r = k // cols
        c = k - r * cols
        query = wp.hash_grid_query(grid, p, radius, e)
        j = wp.int32(0)
        while wp.hash_grid_query_next(query, j):
            lj = j - base
            rj = lj // cols
            cj = lj - rj * cols
            near = wp.abs(rj - r) <= 2 and wp.abs(cj - c) <= 2
            if rj < rows - 1 and cj < cols - 1 and not near:
                for t in range(2):
                    tri = _tri_vertices(base, cols, lj, t)
                    side = contact_side(x, p, tri, reach)
                    if side != 0.0:
                        if m < cap:
                            slot = e * cap + m
                            pair_p[slot] = base + k
                            pair_tri[slot] = tri
                            pair_side[slot] = side
                            m += 1
                        else:
                            lost += 1
    count[e] = m
    overflow[e] = lost


@wp.func
def ground(xs: Any, x0: wp.vec3, i: int, thickness: float, mu: float):
    """Push particle ``i`` to z >= thickness; position-based Coulomb friction on the substep's slide.

    The tangential displacement is cancelled up to mu * depth (static) and shortened by it otherwise
    (dynamic), which decelerates a sliding particle by mu * g (Macklin et al. 2014, Sec. 6.1). ``x0``
    is the particle's start-of-substep position. Generic in the array type (``Any``): the env-thread
    and the block-per-env kernels share it.
    """
    p = xs[i]
    depth = thickness - p[2]
    if depth > 0.0:
        dxt = wp.vec3(p[0] - x0[0], p[1] - x0[1], 0.0)
        scale = wp.min(1.0, mu * depth / wp.max(wp.length(dxt), 1.0e-12))
        xs[i] = wp.vec3(p[0] - scale * dxt[0], p[1] - scale * dxt[1], thickness)


@wp.func
def _ground_weight(w: float, z: float, push_z: float, floor: float) -> float:
    """Inverse mass for a contact push with vertical component ``push_z``: 0 if it drives a grounded
    particle (z <= floor) down."""
    if z <= floor and push_z < 0.0:
        return 0.0
    return w


@wp.func
def _layer_friction(xs: Any, ws: Any, xp: Any, vs: Any, dt: float, ip: int, tri: wp.vec3i, bary: wp.vec3,
                    n: wp.vec3, limit: float):  # fmt: skip
    """Cancel the substep's tangential slide of particle ``ip`` on triangle ``tri`` up to ``limit``.

    Generic in the array types (``Any``): the env-thread and the block-per-env kernels share it."""
    d = xs[ip] - (xp[ip] - dt * vs[ip])
    for j in range(3):
        k = tri[j]
        d = d - bary[j] * (xs[k] - (xp[k] - dt * vs[k]))
    d_t = d - wp.dot(d, n) * n
    slide = wp.length(d_t)
    denom = (
        ws[ip]
        + bary[0] * bary[0] * ws[tri[0]]
        + bary[1] * bary[1] * ws[tri[1]]
        + bary[2] * bary[2] * ws[tri[2]]
    )
    if slide > 1.0e-12 and denom > 0.0:
        corr = (-wp.min(1.0, limit / slide) / denom) * d_t
        xs[ip] = xs[ip] + ws[ip] * corr
        for j in range(3):
            k = tri[j]
            xs[k] = xs[k] - (ws[k] * bary[j]) * corr


@wp.func
def project_pair(xs: Any, ws: Any, xp: Any, vs: Any, base: int, slot: int, pair_p: wp.array(dtype=int),
                 pair_tri: wp.array(dtype=wp.vec3i), pair_side: wp.array(dtype=float), thickness: float,
                 dt: float, mu: float):  # fmt: skip
    """Push pair ``slot``'s particle to >= thickness on its recorded side of its triangle, with layer
    friction ``mu``; indices are local to ``base`` (0: global), so both XPBD kernels share it."""
    ip = base + pair_p[slot]
    tri = pair_tri[slot] + wp.vec3i(base)
    p = xs[ip]
    a = xs[tri[0]]
    b = xs[tri[1]]
    c = xs[tri[2]]
    nrm = wp.cross(b - a, c - a)
    n_len = wp.length(nrm)
    if n_len > 1.0e-12:
        n = (pair_side[slot] / n_len) * nrm
        gap = wp.dot(p - a, n) - thickness
        bary = _barycentric(p, a, b, c)
        inside = bary[0] > -0.05 and bary[1] > -0.05 and bary[2] > -0.05
        if gap < 0.0 and inside:
            # a particle resting on the ground cannot be pushed into it: infinite mass for this push
            # (shock propagation), so stacked layers rest on the lowest one
            floor = thickness + 1.0e-4
            wp_ = _ground_weight(ws[ip], p[2], n[2], floor)
            wa = _ground_weight(ws[tri[0]], a[2], -n[2], floor)
            wb = _ground_weight(ws[tri[1]], b[2], -n[2], floor)
            wc = _ground_weight(ws[tri[2]], c[2], -n[2], floor)
            denom = wp_ + bary[0] * bary[0] * wa + bary[1] * bary[1] * wb + bary[2] * bary[2] * wc
            if denom > 0.0:
                s = -gap / denom
                xs[ip] = p + (s * wp_) * n
                xs[tri[0]] = a - (s * wa * bary[0]) * n
                xs[tri[1]] = b - (s * wb * bary[1]) * n
                xs[tri[2]] = c - (s * wc * bary[2]) * n
            if mu > 0.0:
                _layer_friction(xs, ws, xp, vs, dt, ip, tri, bary, n, -gap * mu)


@wp.func
def project_pairs(
    x: wp.array(dtype=wp.vec3),
    w: wp.array(dtype=float),
    e: int,
    cap: int,
    pair_p: wp.array(dtype=int),
    pair_tri: wp.array(dtype=wp.vec3i),
    pair_side: wp.array(dtype=float),
    count: wp.array(dtype=int),
    thickness: float,
    x_pred: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    dt: float,
    mu: float,
):
    """Push each listed particle to >= thickness on its recorded side of its triangle (hard contact),
    with Coulomb friction ``mu`` between the layers.

    Friction acts on the substep's relative tangential slide of the particle against the triangle's
    contact point (start-of-substep positions are ``x_pred - dt v``): cancelled up to mu * depth
    (static), shortened by it otherwise (dynamic), as on the ground.
    """
    for m in range(count[e]):
        project_pair(x, w, x_pred, v, 0, e * cap + m, pair_p, pair_tri, pair_side, thickness, dt, mu)

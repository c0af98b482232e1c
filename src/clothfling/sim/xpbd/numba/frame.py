"""The CPU cloth path's control frame: ``xpbd.warp.kernels.frame_kernel`` and ``guard_kernel`` over env
blocks.

``frame_blocks`` is the one call per control frame and thread: each block of ``LANES`` envs is copied
from the backend's (E, n_max, 3) arrays into its lane-innermost scratch, searched for contact pairs,
advanced ``substeps`` XPBD steps, copied back and guarded. Why the copy: the backend keeps Warp's
(E, n_max, 3) state, so positions() stays a zero-copy view that callers may read and write, and the
two copies cost ~1 % of a frame (measured: 0.1 of ~9 ms per 16-env block).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from clothfling.sim.xpbd.numba.contact import find_pairs
from clothfling.sim.xpbd.numba.kernels import F0, F1, JIT, LANES, aero, constraints, live_rows
from clothfling.sim.xpbd.numba.push import project_pairs
from clothfling.sim.xpbd.numba.simd import ground_live, ground_simd, predict_live, predict_simd


@njit(**JIT)
def predict(x, v, xp, f, w, n_all, dt, gravity, decay, rows, cols):
    """Symplectic Euler prediction of the free particles; xp keeps it (``frame_kernel``)."""
    full = live_rows(rows) * cols
    for k in range(full):
        predict_live(x, v, xp, f, w, rows, k, k // cols, dt, gravity, decay)
    for k in range(full, n_all):
        predict_simd(x, v, xp, f, w, rows, k, k // cols, dt, gravity, decay)


@njit(**JIT)
def kinematic(x, v, xp, gf, gt, held, t, frame_t, cols):
    """Held corners linear from the frame's start gf to its target gt (2, 3, LANES) at fraction t."""
    for k in range(2):
        ci = k * (cols - 1)
        for lan in range(held.shape[1]):
            on = held[k, lan] != 0
            for a in range(3):
                step = gt[k, a, lan] - gf[k, a, lan]
                p = gf[k, a, lan] + t * step
                x[a, ci, lan] = p if on else x[a, ci, lan]
                xp[a, ci, lan] = p if on else xp[a, ci, lan]
                v[a, ci, lan] = step / frame_t if on else v[a, ci, lan]


@njit(**JIT)
def ground_and_velocity(x, v, xp, w, n_all, dt, thickness, mu, rows, cols):
    """``xpbd.contact.ground`` (z >= thickness, Coulomb friction) and v += (x - x_pred) / dt."""
    full = live_rows(rows) * cols
    for k in range(full):
        ground_live(x, v, xp, w, rows, k, k // cols, dt, thickness, mu)
    for k in range(full, n_all):
        ground_simd(x, v, xp, w, rows, k, k // cols, dt, thickness, mu)


@njit(**JIT)
def substeps(s, p, b, rows_max, rows, geo, gf, gt, held, mt, pairs, count):
    """All substeps of block b's frame. s: its scratch (x, v, xp, f, w, lam); mt (4, L) its lanes'
    kernel materials (a_shear, a_bend, decay, mu); pairs as ``frame_blocks``'."""
    x, v, xp, f, w, lam = s
    pp, ptri, pside = pairs
    n_env, n_max = count.shape[0], p.n_max
    cols, n_sub = p.cols, p.substeps
    dt, thickness = p.dt, p.thickness
    n_all = rows_max * cols
    frame_t = dt * np.float32(n_sub)
    for sub in range(n_sub):
        if (p.k_drag > F0 or p.k_lift > F0) and sub % p.aero_every == 0:
            aero(x, v, f, rows_max, cols, p.k_drag, p.k_lift, rows)
        predict(x, v, xp, f, w, n_all, dt, p.gravity, mt[2], rows, cols)
        kinematic(x, v, xp, gf, gt, held, np.float32(sub + 1) / np.float32(n_sub), frame_t, cols)
        for it in range(p.iterations):
            constraints(x, w, lam, rows_max, cols, geo, p, it, rows, mt)
            for lan in range(LANES):
                e = min(b * LANES + lan, n_env - 1)
                if b * LANES + lan < n_env and rows[lan] > 0 and count[e] > 0:
                    project_pairs(
                        x,
                        w,
                        xp,
                        v,
                        lan,
                        e * n_max,
                        count[e],
                        pp[e],
                        ptri[e],
                        pside[e],
                        thickness,
                        dt,
                        p.mu_self,
                    )
        ground_and_velocity(x, v, xp, w, n_all, dt, thickness, mt[3], rows, cols)


@njit(**JIT)
def load_block(b, x, v, w, rows, rest, g_from, g_to, held, flags, mat, s, lane):
    """Copy envs b * LANES .. into block scratch s; padding lanes and flagged envs get rows 0.

    x, v (E, n_max, 3); w (E, n_max); mat (E, 4); lane: (rows (L,), geo (5, L), gf, gt (2, 3, L),
    held (2, L), mat (4, L)). Returns the block's largest row count.
    """
    xb, vb, _, _, wb, _ = s
    rb, geo, gf, gt, hb, mb = lane
    n_env, n_max = x.shape[0], x.shape[1]
    rows_max = 0
    for lan in range(LANES):
        e = b * LANES + lan
        real = e < n_env
        rb[lan] = rows[e] if (real and flags[min(e, n_env - 1)] == 0) else 0
        rows_max = max(rows_max, rb[lan])
        for k in range(n_max):
            for a in range(3):
                xb[a, k, lan] = x[e, k, a] if real else F0
                vb[a, k, lan] = v[e, k, a] if real else F0
            wb[k, lan] = w[e, k] if real else F0
        dx, dy = (rest[e, 0], rest[e, 1]) if real else (F1, F1)
        geo[0, lan], geo[1, lan] = dx, dy
        geo[2, lan], geo[3, lan] = np.float32(2.0) * dx, np.float32(2.0) * dy
        geo[4, lan] = np.sqrt(dx * dx + dy * dy)
        for j in range(4):
            mb[j, lan] = mat[e, j] if real else F0
        for k in range(2):
            hb[k, lan] = held[e, k] if real else 0
            for a in range(3):
                gf[k, a, lan] = g_from[e, k, a] if real else F0
                gt[k, a, lan] = g_to[e, k, a] if real else F0
    return rows_max


@njit(**JIT)
def store_block(b, x, v, g_from, s, lane, rows_max, cols):
    """Copy the block's live envs back; their frame-start grasp becomes the reached target."""
    xb, vb = s[0], s[1]
    rb, gt = lane[0], lane[3]
    n_env = x.shape[0]
    for lan in range(LANES):
        e = b * LANES + lan
        if e >= n_env or rb[lan] == 0:
            continue
        for k in range(rows_max * cols):
            for a in range(3):
                x[e, k, a] = xb[a, k, lan]
                v[e, k, a] = vb[a, k, lan]
        for k in range(2):
            for a in range(3):
                g_from[e, k, a] = gt[k, a, lan]


@njit(inline="always", **JIT)
def edge_long(x, i, j, limit):
    """|x_j - x_i| > limit [m] (``xpbd.warp.kernels._particle_bad``'s edge test)."""
    d0, d1, d2 = x[j, 0] - x[i, 0], x[j, 1] - x[i, 1], x[j, 2] - x[i, 2]
    return np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) > limit


@njit(**JIT)
def guard(x, v, rows, dx, dy, flag, cols, max_speed, max_stretch):
    """``xpbd.warp.kernels.guard_kernel`` for one env: x, v (n_max, 3). Returns its new flag."""
    bad = flag != 0
    for r in range(rows):
        for c in range(cols):
            if bad:
                break
            i = r * cols + c
            v0, v1, v2 = v[i, 0], v[i, 1], v[i, 2]
            finite = np.isfinite(x[i, 0]) and np.isfinite(x[i, 1]) and np.isfinite(x[i, 2])
            finite = finite and np.isfinite(v0) and np.isfinite(v1) and np.isfinite(v2)
            bad = not finite or np.sqrt(v0 * v0 + v1 * v1 + v2 * v2) > max_speed
            bad = bad or (c + 1 < cols and edge_long(x, i, i + 1, max_stretch * dx))
            bad = bad or (r + 1 < rows and edge_long(x, i, i + cols, max_stretch * dy))
    if bad:
        for k in range(rows * cols):
            finite = np.isfinite(x[k, 0]) and np.isfinite(x[k, 1]) and np.isfinite(x[k, 2])
            for a in range(3):
                x[k, a] = x[k, a] if finite else F0
                v[k, a] = F0
    return 1 if bad else 0


@njit(**JIT)
def frame_block(
    b, x, v, w, rows, rest, g_from, g_to, held, flags, mat, pairs, count, lost, scratch, lanes, tables, p,
    search,
):  # fmt: skip
    """Block b's frame: load its envs, find their contact pairs, run the substeps, store, guard."""
    cols = p.cols
    n_env, n_max = x.shape[0], x.shape[1]
    s = (scratch[0][b], scratch[1][b], scratch[2][b], scratch[3][b], scratch[4][b], scratch[5][b])
    lane = (lanes[0][b], lanes[1][b], lanes[2][b], lanes[3][b], lanes[4][b], lanes[5][b])
    guard_envs(b, x, v, rows, rest, flags, p)  # the incoming state (``XpbdCloth.guard``)
    rows_max = load_block(b, x, v, w, rows, rest, g_from, g_to, held, flags, mat, s, lane)
    for lan in range(LANES):
        e = b * LANES + lan
        if e < n_env:
            count[e] = 0
        if search[0] >= F0 and lane[0][lan] > 0:
            tab = (
                tables[0][b],
                tables[1][b],
                tables[2][b],
                tables[3][b],
                tables[4][b],
                tables[5][b],
                tables[6][b],
                tables[7][b],
                tables[8][b],
                tables[9][b],
            )
            stamp = (np.int64(search[2]) * LANES + lan) * 2  # even, unique per (frame, lane)
            m, dropped = find_pairs(
                s[0],
                lan,
                e * n_max,
                lane[0][lan],
                cols,
                lane[1][0, lan],
                lane[1][1, lan],
                search[0],
                search[1],
                pairs[0][e],
                pairs[1][e],
                pairs[2][e],
                tab,
                stamp,
            )
            count[e], lost[e] = m, dropped
    if rows_max > 0:
        substeps(s, p, b, rows_max, lane[0], lane[1], lane[2], lane[3], lane[4], lane[5], pairs, count)
    store_block(b, x, v, g_from, s, lane, rows_max, cols)
    guard_envs(b, x, v, rows, rest, flags, p)


@njit(**JIT)
def guard_envs(b, x, v, rows, rest, flags, p):
    """``guard`` over the envs of block b, in place on their flags."""
    for lan in range(LANES):
        e = b * LANES + lan
        if e < x.shape[0]:
            flags[e] = guard(
                x[e],
                v[e],
                rows[e],
                rest[e, 0],
                rest[e, 1],
                flags[e],
                p.cols,
                p.max_speed,
                p.max_stretch,
            )


@njit(**JIT)
def frame_blocks(
    b0,
    b1,
    x,
    v,
    w,
    rows,
    rest,
    g_from,
    g_to,
    held,
    flags,
    mat,
    pairs,
    count,
    lost,
    scratch,
    lanes,
    tables,
    p,
    search,
):
    """Advance blocks b0 .. b1 - 1 one control frame and guard them (``frame_kernel`` + ``guard_kernel``).

    x, v (E, n_max, 3) [m], [m/s]; w (E, n_max) [1/kg]; rows (E,); rest (E, 2) [m]; g_from, g_to
    (E, 2, 3) [m]; held (E, 2); flags (E,); mat (E, 4) kernel materials (``materials.KERNEL_FIELDS``).
    pairs: (pp (E, cap), ptri (E, cap, 3), pside (E, cap)), as Warp's; count, lost (E,) pairs kept /
    dropped; scratch, lanes, tables: per-block arrays (see ``backend``); p: ``FrameParams`` (numba
    scalars); search: (reach [m], 1 / cell [1/m], frame number), reach < 0 without self-contact.
    Blocks share no memory and the GIL is released, so threads may run disjoint block ranges at once.
    """
    for b in range(b0, b1):
        frame_block(
            b,
            x,
            v,
            w,
            rows,
            rest,
            g_from,
            g_to,
            held,
            flags,
            mat,
            pairs,
            count,
            lost,
            scratch,
            lanes,
            tables,
            p,
            search,
        )

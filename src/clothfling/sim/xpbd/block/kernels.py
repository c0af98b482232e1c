"""Block-per-env Warp kernels of the grid-cloth XPBD: one block per env, lanes over particles or over
the constraints of one colour (the pieces; ``frame`` assembles the kernels).

Why: ``xpbd.warp.kernels.frame_kernel`` runs one thread per env, so a GPU sees only E threads. Here a block of
``block_dim`` lanes shares the env; lanes loop ``for k in range(lane, n, block_dim)`` (MuJoCo Warp's
pattern) and meet at ``block_sync`` (``__syncthreads`` on CUDA) between colours. On the CPU Warp runs
tile kernels with block_dim 1, so the same code (and the same order) runs in CI.

Where the state lives: in the flat global arrays of ``xpbd.warp.backend.XpbdCloth`` (env ``e`` from
``base = e * n_max``; an env's ~30 KB stays in the SM's L1/L2 while its block runs), not in
shared-memory tiles as NvCloth does. Warp 1.19 synchronises the block after every write to a tile
element (``tile_element_assign`` in warp/native/tile.h), which is undefined on CUDA inside the
divergent lane loops used here, and measurably wrong with Warp's multi-lane CPU blocks
(tests/sim/test_block_kernel.py). Shared tiles hold only per-lane values that every lane writes exactly
once (the guard's reduction, the pair search's prefix sum). Flat 1-D arrays and a scalar
``wp.tid()`` also let Warp compile the CPU build with its contiguous-stride specialisation (3-4x
faster than 2-D per-env views, measured).

Same physics as ``xpbd.warp.kernels`` from the same parameters, with three differences of order only:
- structural edges run as a wavefront, row by row: the row's even then odd along-row edges, then its
  down edges (3 colours a row), instead of row-major, so tension still travels from the grasped edge
  to the free edge within one sweep;
- aerodynamic forces are computed per triangle, then gathered per vertex in a fixed order (no
  scatter), so sums round differently;
- the divergence guard runs at the end of the frame kernel instead of in its own launch.
- self-contact pairs are projected colour by colour (``colour_pairs``: a greedy colouring of each
  frame's pair list, pairs of one colour share no particle; the few past 31 colours run in list order
  on lane 0), instead of in list order.
The pair search gives the reference's pair lists (particle order, then hash-query order), with local
indices.
"""

from __future__ import annotations

from typing import Any

import warp as wp

from clothfling.sim.warp_funcs import aero_vertex_force
from clothfling.sim.xpbd.constraints import LAM_SLOTS, _project

wp.set_module_options({"enable_backward": False})


@wp.func_native("WP_TILE_SYNC();")
def block_sync(): ...  # block barrier: __syncthreads on CUDA, a fiber switch (or nothing) on the CPU


@wp.func
def _pair_count(n: int, colour: int) -> int:
    """How many of 0 .. n-1 lie in colour ``colour`` (0/1) of blocks of two: k % 4 in {2c, 2c + 1}."""
    return (n // 4) * 2 + wp.clamp(n % 4 - 2 * colour, 0, 2)


@wp.func
def _pair_member(j: int, colour: int) -> int:
    """The ``j``-th index of that colour: 4 (j // 2) + 2 colour + j % 2."""
    return 4 * (j // 2) + 2 * colour + j % 2


@wp.func
def _bend_sweep(xs: Any, ws: Any, lam: Any, base: int, lane: int, bd: int, rows: int, cols: int, dx: float,
                dy: float, alpha_t: float, mode: int):  # fmt: skip
    """Skip-one bending in the reference's 4 colours: (c, c + 2) by column pairs, then (r, r + 2).

    Lanes enumerate a colour's members directly (one division each, nothing skipped)."""
    for colour in range(2):
        m = _pair_count(cols - 2, colour)  # columns of this colour per row
        for q in range(lane, rows * m, bd):
            r = q // m
            i = base + r * cols + _pair_member(q - r * m, colour)
            _project(xs, ws, lam, i * LAM_SLOTS + 4, i, i + 2, 2.0 * dx, alpha_t, mode)
        block_sync()
    for colour in range(2):
        m = _pair_count(rows - 2, colour)  # rows of this colour
        for q in range(lane, m * cols, bd):
            j = q // cols
            i = base + _pair_member(j, colour) * cols + q - j * cols
            _project(xs, ws, lam, i * LAM_SLOTS + 5, i, i + 2 * cols, 2.0 * dy, alpha_t, mode)
        block_sync()


@wp.func
def _shear_sweep(xs: Any, ws: Any, lam: Any, base: int, lane: int, bd: int, rows: int, cols: int, diag: float,
                 alpha_t: float, mode: int):  # fmt: skip
    """Both diagonals of the cells of one (row, column) parity per colour, 4 colours."""
    for k in range(4):
        pr = k // 2
        pc = k % 2
        nc = (cols - pc) // 2  # cells of column parity pc per row
        for q in range(lane, ((rows - pr) // 2) * nc, bd):
            a = q // nc
            i = base + (pr + 2 * a) * cols + pc + 2 * (q - a * nc)
            _project(xs, ws, lam, i * LAM_SLOTS + 2, i, i + cols + 1, diag, alpha_t, mode)
            _project(xs, ws, lam, i * LAM_SLOTS + 3, i + 1, i + cols, diag, alpha_t, mode)
        block_sync()


@wp.func
def _stretch_wavefront(xs: Any, ws: Any, lam: Any, base: int, lane: int, bd: int, rows: int, cols: int,
                       dx: float, dy: float, alpha_t: float, mode: int):  # fmt: skip
    """Structural edges row by row: even along-row edges, odd ones, then the row's down edges."""
    half = cols // 2
    for r in range(rows):
        for parity in range(2):
            for q in range(lane, half, bd):
                i = base + r * cols + 2 * q + parity
                if 2 * q + parity + 1 < cols:
                    _project(xs, ws, lam, i * LAM_SLOTS, i, i + 1, dx, alpha_t, mode)
            block_sync()
        if r + 1 < rows:
            for c in range(lane, cols, bd):
                i = base + r * cols + c
                _project(xs, ws, lam, i * LAM_SLOTS + 1, i, i + cols, dy, alpha_t, mode)
            block_sync()


NCOL = wp.constant(32)
"""Pair colours: 31 parallel ones (bits of an int32 mask per particle) and a last, serial one."""


@wp.func
def colour_pairs(e: int, base: int, s0: int, count: int, pair_p: wp.array(dtype=int),
                 pair_tri: wp.array(dtype=wp.vec3i), pmask: wp.array(dtype=int),
                 pair_col: wp.array(dtype=int), order: wp.array(dtype=int), cstart: wp.array(dtype=int),
                 cursor: wp.array(dtype=int),
                 ncol: wp.array(dtype=int)):  # fmt: skip
    """Greedy colouring of env ``e``'s ``count`` pairs (one lane): each takes the lowest colour that
    none of its 4 particles holds yet; ``order[s0 + ...]`` lists the pairs colour by colour, colour
    ``j`` in ``cstart[e * (NCOL + 1) + j ..  j + 1]``; ``ncol[e]`` colours used. ``pmask`` starts at 0."""
    c0 = e * (NCOL + 1)
    for j in range(NCOL + 1):
        cstart[c0 + j] = 0
    top = wp.int32(0)
    for m in range(count):
        ip = base + pair_p[s0 + m]
        tri = pair_tri[s0 + m] + wp.vec3i(base)
        used = pmask[ip] | pmask[tri[0]] | pmask[tri[1]] | pmask[tri[2]]
        col = wp.int32(0)
        while col < NCOL - 1 and ((used >> col) & 1) != 0:
            col += 1
        if col < NCOL - 1:
            bit = wp.int32(1) << col
            pmask[ip] = pmask[ip] | bit
            for j in range(3):
                pmask[tri[j]] = pmask[tri[j]] | bit
        pair_col[s0 + m] = col
        cstart[c0 + col + 1] = cstart[c0 + col + 1] + 1
        top = wp.max(top, col + 1)
    for j in range(NCOL):
        cstart[c0 + j + 1] = cstart[c0 + j + 1] + cstart[c0 + j]
        cursor[c0 + j] = cstart[c0 + j]
    for m in range(count):
        col = pair_col[s0 + m]
        order[s0 + cursor[c0 + col]] = m
        cursor[c0 + col] = cursor[c0 + col] + 1
    ncol[e] = top


@wp.func
def _aero(xs: Any, vs: Any, f: wp.array(dtype=wp.vec3), f_tri: wp.array(dtype=wp.vec3), base: int, lane: int,
          bd: int, rows: int, cols: int, k_drag: float, k_lift: float):  # fmt: skip
    """Air force per vertex into ``f`` (E*n_max,) [N]: each triangle's share to ``f_tri`` (E*2*n_max,),
    then every vertex sums its (up to) six triangles in a fixed order."""
    nc = (rows - 1) * (cols - 1)
    for q in range(lane, nc, bd):
        i = base + (q // (cols - 1)) * cols + q % (cols - 1)
        t0 = aero_vertex_force(xs[i], xs[i + cols], xs[i + cols + 1], vs[i], vs[i + cols], vs[i + cols + 1],
                               k_drag, k_lift)  # fmt: skip
        t1 = aero_vertex_force(xs[i], xs[i + cols + 1], xs[i + 1], vs[i], vs[i + cols + 1], vs[i + 1],
                               k_drag, k_lift)  # fmt: skip
        f_tri[2 * i] = t0
        f_tri[2 * i + 1] = t1
    block_sync()
    for k in range(lane, rows * cols, bd):
        r = k // cols
        c = k - r * cols
        acc = wp.vec3(0.0)
        t = 2 * (base + k)
        if r < rows - 1 and c < cols - 1:  # this cell's i00: both triangles
            acc = acc + f_tri[t] + f_tri[t + 1]
        if r > 0 and c < cols - 1:  # cell above: its i10, triangle 0
            acc = acc + f_tri[t - 2 * cols]
        if r > 0 and c > 0:  # cell above-left: its i11, both triangles
            acc = acc + f_tri[t - 2 * cols - 2] + f_tri[t - 2 * cols - 1]
        if r < rows - 1 and c > 0:  # cell to the left: its i01, triangle 1
            acc = acc + f_tri[t - 1]
        f[base + k] = acc


@wp.func
def _particle_bad(xs: Any, vs: Any, i: int, k: int, rows: int, cols: int, dx: float, dy: float,
                  max_speed: float, max_stretch: float) -> int:  # fmt: skip
    """``xpbd.warp.kernels._particle_bad`` of particle ``i`` (global), local index ``k``."""
    r = k // cols
    c = k - r * cols
    p = xs[i]
    bad = wp.int32(0)
    if not (wp.isfinite(p) and wp.isfinite(vs[i])):  # noqa: SIM114
        bad = 1
    elif wp.length(vs[i]) > max_speed:
        bad = 1
    else:
        if c + 1 < cols:  # noqa: SIM102
            if wp.length(xs[i + 1] - p) > max_stretch * dx:
                bad = 1
        if r + 1 < rows:  # noqa: SIM102
            if wp.length(xs[i + cols] - p) > max_stretch * dy:
                bad = 1
    return bad

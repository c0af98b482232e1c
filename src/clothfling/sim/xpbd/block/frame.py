"""The block-per-env kernels (``kernels`` holds their pieces): the frame kernel with the guard
fused at its end, the self-contact pair search, cell centres and the in-graph gripper release.

Kernels are built per block_dim because their shared tiles need compile-time shapes; each is its
own Warp module (``module="unique"``) and is cached here. On the CPU a module's "shared" memory is one
static buffer (warp/native/tile.h), so two CPU threads must not run the same module at once: ``copy``
builds a separate module (own buffer) per CPU thread. Launch them with
``wp.launch(k, dim=envs * block_dim, block_dim=block_dim, ...)``: a scalar ``wp.tid()`` and flat 1-D
arrays let Warp's CPU build use its contiguous-stride specialisation. ``env0`` offsets the env index
so that disjoint env ranges can run from parallel CPU threads.
"""

from __future__ import annotations

import warp as wp

from clothfling.sim.warp_funcs import query_radius
from clothfling.sim.xpbd.block import kernels as B
from clothfling.sim.xpbd.block.kernels import block_sync
from clothfling.sim.xpbd.constraints import LAM_ACC, LAM_FRESH, LAM_NONE
from clothfling.sim.xpbd.contact import _tri_vertices, contact_side, ground, project_pair
from clothfling.sim.xpbd.params import FrameParamsWp

wp.set_module_options({"enable_backward": False})

_CACHE: dict[tuple, object] = {}


def frame_kernel(block_dim: int, copy: int = 0):
    """The frame kernel run by blocks of ``block_dim`` lanes: launch ``dim = envs * block_dim``."""
    key = ("frame", block_dim, copy)
    if key in _CACHE:
        return _CACHE[key]
    BD, COPY = block_dim, copy

    @wp.kernel(module="unique", enable_backward=False)
    def block_frame_kernel(
        x: wp.array(dtype=wp.vec3),  # (E*n_max,) [m] world
        v: wp.array(dtype=wp.vec3),  # (E*n_max,) [m/s]
        x_prev: wp.array(dtype=wp.vec3),  # (E*n_max,) [m] substep prediction (scratch)
        w: wp.array(dtype=float),  # (E*n_max,) [1/kg], held corners 0
        lam: wp.array(dtype=float),  # (E*n_max*LAM_SLOTS,) multipliers (substep scratch)
        f: wp.array(dtype=wp.vec3),  # (E*n_max,) [N] air force, held across aero_every substeps
        f_tri: wp.array(dtype=wp.vec3),  # (E*2*n_max,) [N] per-triangle vertex share (scratch)
        rows_arr: wp.array(dtype=int),  # (E,)
        rest: wp.array(dtype=wp.vec2),  # (E,) [m] (col, row) spacing
        targets: wp.array(dtype=wp.vec3),  # (E*n_frames*2,) [m] grasp targets, frame-major per env
        n_frames: int,
        frame: int,
        grasp_from: wp.array(dtype=wp.vec3),  # (E*2,) [m]
        grasp_to: wp.array(dtype=wp.vec3),  # (E*2,) [m] set to this frame's target
        held: wp.array(dtype=int),  # (E*2,)
        flags: wp.array(dtype=int),  # (E,)
        mat: wp.array(dtype=wp.vec4),  # (E,) a_shear, a_bend, decay, mu (materials.KERNEL_FIELDS)
        pair_p: wp.array(dtype=int),  # (E*cap,) local particle
        pair_tri: wp.array(dtype=wp.vec3i),  # (E*cap,) local triangle
        pair_side: wp.array(dtype=float),  # (E*cap,)
        pair_order: wp.array(dtype=int),  # (E*cap,) list slots colour by colour
        pair_cstart: wp.array(dtype=int),  # (E*(NCOL+1),) colour starts in pair_order
        pair_ncol: wp.array(dtype=int),  # (E,) colours used
        pair_cap: int,
        env0: int,
        p: FrameParamsWp,  # the frame's scalars (params.FrameParams)
    ):
        """Advance env ``env0 + tid // block_dim`` one control frame, then run the divergence guard."""
        tid = wp.tid()
        bd = BD  # the launch's block_dim, as a compile-time constant
        e = env0 + tid // bd + COPY * 0  # COPY only makes each copy its own module
        lane = tid - (tid // bd) * bd
        if flags[e] != 0:  # uniform over the block: every lane returns
            return
        cols = p.cols
        n_max = p.n_max
        substeps = p.substeps
        iterations = p.iterations
        stretch_passes = p.stretch_passes
        bend_once = p.bend_once
        stretch_rigid = p.stretch_rigid
        aero_every = p.aero_every
        dt = p.dt
        gravity = p.gravity
        a_stretch = p.a_stretch
        k_drag = p.k_drag
        k_lift = p.k_lift
        thickness = p.thickness
        mu_self = p.mu_self
        max_speed = p.max_speed
        max_stretch = p.max_stretch
        base = e * n_max
        rows = rows_arr[e]
        n = rows * cols
        dx = rest[e][0]
        dy = rest[e][1]
        m = mat[e]
        a_shear = m[0]
        a_bend = m[1]
        decay = m[2]
        mu = m[3]
        bad_s = wp.tile_zeros(shape=BD, dtype=int, storage="shared")  # (block_dim,) written uniformly
        g = wp.vec3(0.0, 0.0, gravity)
        from0 = grasp_from[2 * e]
        from1 = grasp_from[2 * e + 1]
        to0 = targets[(e * n_frames + frame) * 2]
        to1 = targets[(e * n_frames + frame) * 2 + 1]
        held0 = held[2 * e]
        held1 = held[2 * e + 1]
        diag = wp.sqrt(dx * dx + dy * dy)
        s0 = e * pair_cap
        c0 = e * (B.NCOL + 1)
        n_col = pair_ncol[e]
        for s in range(substeps):
            if (k_drag > 0.0 or k_lift > 0.0) and s % aero_every == 0:
                B._aero(x, v, f, f_tri, base, lane, bd, rows, cols, k_drag, k_lift)
            t = float(s + 1) / float(substeps)
            for k in range(lane, n, bd):  # predict; held corners move on their line (kinematic)
                i = base + k
                if k == 0 and held0 != 0:
                    x[i] = from0 + t * (to0 - from0)
                    v[i] = (to0 - from0) / (dt * float(substeps))
                elif k == cols - 1 and held1 != 0:
                    x[i] = from1 + t * (to1 - from1)
                    v[i] = (to1 - from1) / (dt * float(substeps))
                elif w[i] > 0.0:
                    vk = v[i] * decay + dt * (g + f[i] * w[i])
                    v[i] = vk
                    x[i] = x[i] + dt * vk
                x_prev[i] = x[i]
            block_sync()
            for it in range(iterations):
                mode = LAM_ACC
                if it == 0:
                    mode = LAM_FRESH
                if it == 0 or bend_once == 0:
                    b_mode = mode
                    if bend_once != 0:
                        b_mode = LAM_NONE
                    B._bend_sweep(x, w, lam, base, lane, bd, rows, cols, dx, dy, a_bend, b_mode)
                B._shear_sweep(x, w, lam, base, lane, bd, rows, cols, diag, a_shear, mode)
                for rep in range(stretch_passes):
                    s_mode = LAM_NONE
                    if stretch_rigid == 0:
                        s_mode = LAM_ACC
                        if it == 0 and rep == 0:
                            s_mode = LAM_FRESH
                    B._stretch_wavefront(x, w, lam, base, lane, bd, rows, cols, dx, dy, a_stretch, s_mode)
                for col in range(n_col):  # self-contact pairs, colour by colour
                    q0 = s0 + pair_cstart[c0 + col]
                    q1 = s0 + pair_cstart[c0 + col + 1]
                    if col < B.NCOL - 1:
                        for q in range(q0 + lane, q1, bd):
                            project_pair(x, w, x_prev, v, base, s0 + pair_order[q], pair_p, pair_tri,
                                           pair_side, thickness, dt, mu_self)  # fmt: skip
                    elif lane == 0:  # the rest, in list order
                        for q in range(q0, q1):
                            project_pair(x, w, x_prev, v, base, s0 + pair_order[q], pair_p, pair_tri,
                                           pair_side, thickness, dt, mu_self)  # fmt: skip
                    block_sync()
            for k in range(lane, n, bd):
                i = base + k
                if w[i] > 0.0:
                    ground(x, x_prev[i] - dt * v[i], i, thickness, mu)
                    v[i] = v[i] + (x[i] - x_prev[i]) / dt
            block_sync()
        bad = wp.int32(0)
        for k in range(lane, n, bd):
            bad = wp.max(bad, B._particle_bad(x, v, base + k, k, rows, cols, dx, dy, max_speed, max_stretch))
        bad_s[lane] = bad
        block_sync()
        any_bad = wp.int32(0)
        for j in range(bd):
            any_bad = wp.max(any_bad, bad_s[j])
        if any_bad != 0:  # zero what is not finite, stop the cloth: nothing downstream reads NaN
            for k in range(lane, n, bd):
                if not wp.isfinite(x[base + k]):
                    x[base + k] = wp.vec3(0.0)
                v[base + k] = wp.vec3(0.0)
        if lane == 0:
            if any_bad != 0:
                flags[e] = 1
            grasp_from[2 * e] = to0
            grasp_from[2 * e + 1] = to1
            grasp_to[2 * e] = to0
            grasp_to[2 * e + 1] = to1

    _CACHE[key] = block_frame_kernel
    return block_frame_kernel


@wp.func
def _scan_particle(grid: wp.uint64, x: wp.array(dtype=wp.vec3), base: int, k: int, rows: int, cols: int,
                   radius: float, reach: float, e: int, write: int, slot: int, room: int,
                   pair_p: wp.array(dtype=int), pair_tri: wp.array(dtype=wp.vec3i),
                   pair_side: wp.array(dtype=float)) -> int:  # fmt: skip
    """Count particle ``k``'s (triangle, side) pairs as ``xpbd.contact.candidates_kernel`` finds them; with
    ``write``, store the first ``room`` of them from ``slot`` on (local indices)."""
    p = x[base + k]
    r = k // cols
    c = k - r * cols
    query = wp.hash_grid_query(grid, p, radius, e)
    j = wp.int32(0)
    m = wp.int32(0)
    while wp.hash_grid_query_next(query, j):
        lj = j - base
        rj = lj // cols
        cj = lj - rj * cols
        near = wp.abs(rj - r) <= 2 and wp.abs(cj - c) <= 2
        if rj < rows - 1 and cj < cols - 1 and not near:
            for t in range(2):
                side = contact_side(x, p, _tri_vertices(base, cols, lj, t), reach)
                if side != 0.0:
                    if write != 0 and m < room:
                        pair_p[slot + m] = k
                        pair_tri[slot + m] = _tri_vertices(0, cols, lj, t)
                        pair_side[slot + m] = side
                    m += 1
    return m


def pairs_kernel(block_dim: int, copy: int = 0):
    """The self-contact pair search: lanes over particles, counts, an in-order prefix sum, writes."""
    key = ("pairs", block_dim, copy)
    if key in _CACHE:
        return _CACHE[key]
    BD, COPY = block_dim, copy

    @wp.kernel(module="unique", enable_backward=False)
    def block_pairs_kernel(
        grid: wp.uint64,
        x: wp.array(dtype=wp.vec3),  # (E*n_max,) [m]
        rows_arr: wp.array(dtype=int),  # (E,)
        rest: wp.array(dtype=wp.vec2),  # (E,) [m]
        flags: wp.array(dtype=int),  # (E,)
        cols: int,
        n_max: int,
        cap: int,
        reach: float,
        pair_p: wp.array(dtype=int),  # (E*cap,) local particle
        pair_tri: wp.array(dtype=wp.vec3i),  # (E*cap,) local triangle
        pair_side: wp.array(dtype=float),  # (E*cap,)
        count: wp.array(dtype=int),  # (E,)
        overflow: wp.array(dtype=int),  # (E,)
        pmask: wp.array(dtype=int),  # (E*n_max,) colour bits per particle (scratch)
        pair_col: wp.array(dtype=int),  # (E*cap,) colour per list slot (scratch)
        pair_order: wp.array(dtype=int),  # (E*cap,) list slots colour by colour
        pair_cstart: wp.array(dtype=int),  # (E*(NCOL+1),)
        pair_cursor: wp.array(dtype=int),  # (E*(NCOL+1),) scratch
        pair_ncol: wp.array(dtype=int),  # (E,)
        env0: int,
    ):
        """Env ``env0 + tid // block_dim``'s pair list in the reference's order (particle, then
        hash-query order), then its colouring (``kernels.colour_pairs``)."""
        tid = wp.tid()
        bd = BD  # the launch's block_dim, as a compile-time constant
        e = env0 + tid // bd + COPY * 0
        lane = tid - (tid // bd) * bd
        if lane == 0:
            count[e] = 0
            pair_ncol[e] = 0
        if flags[e] != 0:
            return
        cnt_s = wp.tile_zeros(shape=BD, dtype=int, storage="shared")  # (block_dim,) pairs per lane
        base = e * n_max
        rows = rows_arr[e]
        n = rows * cols
        radius = query_radius(reach, rest[e][0], rest[e][1])  # as contact.candidates_kernel
        total = wp.int32(0)  # pairs found so far; the same in every lane
        for c0 in range(0, n, bd):
            k = c0 + lane
            mine = wp.int32(0)
            if k < n:
                mine = _scan_particle(grid, x, base, k, rows, cols, radius, reach, e, 0, 0, 0,
                                      pair_p, pair_tri, pair_side)  # fmt: skip
            cnt_s[lane] = mine
            block_sync()
            before = wp.int32(0)
            chunk = wp.int32(0)
            for j in range(bd):
                if j < lane:
                    before += cnt_s[j]
                chunk += cnt_s[j]
            start = total + before
            if mine > 0 and start < cap:
                room = cap - start
                _scan_particle(grid, x, base, k, rows, cols, radius, reach, e, 1, e * cap + start, room,
                               pair_p, pair_tri, pair_side)  # fmt: skip
            total += chunk
            block_sync()  # cnt_s is rewritten by the next chunk
        listed = wp.min(total, cap)
        if lane == 0:
            count[e] = listed
            overflow[e] = wp.max(total - cap, 0)
        for k in range(lane, n, bd):
            pmask[base + k] = 0
        block_sync()
        if lane == 0 and listed > 0:
            B.colour_pairs(e, base, e * cap, listed, pair_p, pair_tri, pmask, pair_col, pair_order,
                           pair_cstart, pair_cursor, pair_ncol)  # fmt: skip

    _CACHE[key] = block_pairs_kernel
    return block_pairs_kernel


@wp.kernel(enable_backward=False)
def centres_kernel(
    x: wp.array(dtype=wp.vec3),  # (E*n_max,) [m]
    rows_arr: wp.array(dtype=int),  # (E,)
    cols: int,
    n_max: int,
    centres: wp.array(dtype=wp.vec3),  # (E*n_max,) [m] quad centre at its i00 slot
):
    """Centre of the cell whose i00 is slot ``tid`` (one thread per slot; non-cells untouched)."""
    i = wp.tid()
    k = i % n_max
    r = k // cols
    c = k - r * cols
    if r < rows_arr[i // n_max] - 1 and c < cols - 1:
        centres[i] = 0.25 * (x[i] + x[i + 1] + x[i + cols] + x[i + cols + 1])


@wp.kernel(enable_backward=False)
def release_kernel(
    held: wp.array(dtype=int),  # (E*2,)
    w: wp.array(dtype=float),  # (E*n_max,) [1/kg]
    inv_mass: wp.array(dtype=float),  # (E*n_max,) [1/kg] free inverse masses
    cols: int,
    n_max: int,
):
    """Open both grippers of env ``tid`` (``set_grasped(False)`` inside a captured graph)."""
    e = wp.tid()
    for k in range(2):
        held[2 * e + k] = 0
        i = e * n_max + k * (cols - 1)
        w[i] = inv_mass[i]

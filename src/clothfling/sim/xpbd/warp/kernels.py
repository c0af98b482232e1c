"""Warp kernels of the grid-cloth XPBD: one thread per env runs a whole control frame.

Why one thread per env: Warp runs CPU kernels on a single scalar thread with ~35 us launch overhead, so
colour-batched launches (about 15 per substep) cost more in launches than in maths at RL batch sizes.
One launch per frame, a sequential Gauss-Seidel sweep over the implicit grid constraints (no index
arrays: neighbours follow from ``row * cols + col``) and envs that never share memory make the batch
bitwise equal to each cloth run alone. The same kernel runs on CUDA, one thread per env.

Layout: flat arrays of length ``E * n_max``, env ``e`` at ``e * n_max + row * cols + col``; only rows
``0 .. rows[e] - 1`` are touched. ``w`` is the inverse mass with held corners zeroed (kinematic).

XPBD proper (Macklin et al. 2016) in small steps (Macklin et al. 2019): every constraint keeps its
multiplier ``lam`` across the iterations of a substep (from 0 in its first sweep), so more iterations
converge to the same compliant material instead of stiffening it. Restarting the multiplier every
sweep instead (PBD with compliance) makes ``k`` sweeps act like ~``k`` times the bending stiffness and,
for shear (alpha-tilde ~2.3 x the pair's inverse mass at 16 substeps), ~7x at 4 sweeps.
``lam`` holds ``LAM_SLOTS`` multipliers per particle slot, one per constraint that starts there.
"""

from __future__ import annotations

import warp as wp

from clothfling.sim.warp_funcs import aero_vertex_force
from clothfling.sim.xpbd.constraints import LAM_SLOTS, constraints_env
from clothfling.sim.xpbd.contact import ground, project_pairs
from clothfling.sim.xpbd.params import FrameParamsWp

# forward only: no adjoints to compile (halves the first-use compile time)
wp.set_module_options({"enable_backward": False})

__all__ = ["LAM_SLOTS", "frame_kernel", "guard_kernel"]


@wp.func
def _aero_triangle(
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    f: wp.array(dtype=wp.vec3),
    i0: int,
    i1: int,
    i2: int,
    k_drag: float,
    k_lift: float,
):
    """Accumulate one triangle's air force on its three vertices (``aero_vertex_force``)."""
    fi = aero_vertex_force(x[i0], x[i1], x[i2], v[i0], v[i1], v[i2], k_drag, k_lift)
    f[i0] = f[i0] + fi
    f[i1] = f[i1] + fi
    f[i2] = f[i2] + fi


@wp.func
def _aero_env(
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    f: wp.array(dtype=wp.vec3),
    base: int,
    rows: int,
    cols: int,
    k_drag: float,
    k_lift: float,
):
    """Aerodynamic force (E*n_max,) [N] of one env, over the two triangles of every grid cell."""
    for k in range(rows * cols):
        f[base + k] = wp.vec3(0.0)
    for r in range(rows - 1):
        for c in range(cols - 1):
            i00 = base + r * cols + c
            i01 = i00 + 1
            i10 = i00 + cols
            i11 = i10 + 1
            _aero_triangle(x, v, f, i00, i10, i11, k_drag, k_lift)
            _aero_triangle(x, v, f, i00, i11, i01, k_drag, k_lift)


@wp.kernel
def frame_kernel(
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    x_prev: wp.array(dtype=wp.vec3),
    f: wp.array(dtype=wp.vec3),
    w: wp.array(dtype=float),
    lam: wp.array(dtype=float),
    rows_arr: wp.array(dtype=int),
    rest: wp.array(dtype=wp.vec2),
    grasp_from: wp.array(dtype=wp.vec3),
    grasp_to: wp.array(dtype=wp.vec3),
    held: wp.array(dtype=int),
    flags: wp.array(dtype=int),
    mat: wp.array(dtype=wp.vec4),
    pair_p: wp.array(dtype=int),
    pair_tri: wp.array(dtype=wp.vec3i),
    pair_side: wp.array(dtype=float),
    pair_count: wp.array(dtype=int),
    pair_cap: int,
    env0: int,
    p: FrameParamsWp,
):
    """Advance env ``tid`` by one control frame of ``substeps`` small XPBD steps.

    Compliances ``a_*`` arrive already divided by dt^2 (alpha-tilde). ``mat`` (E,) holds each env's
    shear and bend alpha-tilde, velocity decay and ground friction (``materials.KERNEL_FIELDS``), so
    envs of one batch may differ in material without a recompile. Flagged envs are frozen.
    ``env0`` offsets the thread index, so disjoint env ranges can run in parallel CPU threads; ``p``
    holds the frame's scalars (``params.FrameParams``).
    """
    e = env0 + wp.tid()
    if flags[e] != 0:
        return
    cols = p.cols
    dt = p.dt
    k_drag = p.k_drag
    k_lift = p.k_lift
    thickness = p.thickness
    mu_self = p.mu_self
    base = e * p.n_max
    rows = rows_arr[e]
    n = rows * cols
    dx = rest[e][0]
    dy = rest[e][1]
    m = mat[e]
    a_shear = m[0]
    a_bend = m[1]
    decay = m[2]
    mu = m[3]
    g = wp.vec3(0.0, 0.0, p.gravity)
    c0 = base
    for s in range(p.substeps):
        if (k_drag > 0.0 or k_lift > 0.0) and s % p.aero_every == 0:
            _aero_env(x, v, f, base, rows, cols, k_drag, k_lift)
        # predict; x_prev keeps the prediction, so v = v_pred + (x - x_pred) / dt below: computing v
        # as (x - x_start) / dt instead quantises g dt^2 (~2.7 um, ~20 float32 ulps at 1 m) and
        # measurably biases free fall (-1 % .. +8 % at 1 .. 5 m height)
        for k in range(n):
            i = base + k
            if w[i] > 0.0:
                v[i] = v[i] * decay + dt * (g + f[i] * w[i])
                x[i] = x[i] + dt * v[i]
            x_prev[i] = x[i]
        # kinematic corners: linear from the frame's start to its target across the substeps
        t = float(s + 1) / float(p.substeps)
        for k in range(2):
            if held[2 * e + k] != 0:
                ci = c0 + k * (cols - 1)
                step = grasp_to[2 * e + k] - grasp_from[2 * e + k]
                x[ci] = grasp_from[2 * e + k] + t * step
                x_prev[ci] = x[ci]
                v[ci] = step / (dt * float(p.substeps))
        for it in range(p.iterations):
            constraints_env(
                x,
                w,
                lam,
                base,
                rows,
                cols,
                dx,
                dy,
                p.a_stretch,
                a_shear,
                a_bend,
                p.stretch_passes,
                it,
                p.bend_once,
                p.stretch_rigid,
            )
            project_pairs(
                x, w, e, pair_cap, pair_p, pair_tri, pair_side, pair_count, thickness, x_prev, v, dt, mu_self
            )
        for k in range(n):
            i = base + k
            if w[i] > 0.0:
                ground(x, x_prev[i] - dt * v[i], i, thickness, mu)
                v[i] = v[i] + (x[i] - x_prev[i]) / dt
    for k in range(2):
        grasp_from[2 * e + k] = grasp_to[2 * e + k]


@wp.func
def _particle_bad(
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    i: int,
    r: int,
    c: int,
    rows: int,
    cols: int,
    dx: float,
    dy: float,
    max_speed: float,
    max_stretch: float,
) -> int:
    """1 if particle ``i`` is non-finite, too fast, or its right/lower structural edge overstretched."""
    p = x[i]
    if not (wp.isfinite(p) and wp.isfinite(v[i])):
        return 1
    if wp.length(v[i]) > max_speed:
        return 1
    # nested ifs on purpose: Warp evaluates both sides of ``and``, which would read past the array
    if c + 1 < cols:  # noqa: SIM102
        if wp.length(x[i + 1] - p) > max_stretch * dx:
            return 1
    if r + 1 < rows:  # noqa: SIM102
        if wp.length(x[i + cols] - p) > max_stretch * dy:
            return 1
    return 0


@wp.kernel
def guard_kernel(
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    rows_arr: wp.array(dtype=int),
    rest: wp.array(dtype=wp.vec2),
    flags: wp.array(dtype=int),
    cols: int,
    n_max: int,
    max_speed: float,
    max_stretch: float,
):
    """Flag env ``tid`` on NaN/Inf, speed > max_speed or a structural edge > max_stretch x rest.

    A flagged env's non-finite positions are zeroed and its velocities cleared, so nothing downstream
    (coverage, observations) ever reads NaN; it stays frozen until restored.
    """
    e = wp.tid()
    base = e * n_max
    rows = rows_arr[e]
    dx = rest[e][0]
    dy = rest[e][1]
    bad = flags[e]
    for r in range(rows):
        for c in range(cols):
            i = base + r * cols + c
            bad = wp.max(bad, _particle_bad(x, v, i, r, c, rows, cols, dx, dy, max_speed, max_stretch))
    if bad != 0:
        flags[e] = 1
        for k in range(rows * cols):
            i = base + k
            p = x[i]
            if not wp.isfinite(p):
                x[i] = wp.vec3(0.0)
            v[i] = wp.vec3(0.0)

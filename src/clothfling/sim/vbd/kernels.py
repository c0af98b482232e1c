"""The VBD backend's own Warp kernels: pinned grasp corners, per-env velocity damping, air forces.

Kept apart from ``backend`` (the ``ClothBackend`` class) because they are the only device code that
backend adds around Newton's ``SolverVBD``; the air force is every Warp path's
``warp_funcs.aero_vertex_force``, so all backends fly the same aerodynamic model.
"""

import warp as wp

from clothfling.sim.warp_funcs import aero_vertex_force


@wp.kernel
def pin_corners(
    q: wp.array(dtype=wp.vec3),
    qd: wp.array(dtype=wp.vec3),
    pin_idx: wp.array(dtype=wp.int32),  # (2E,) global particle index of corner 0/1 per env
    pin_held: wp.array(dtype=wp.int32),  # (2E,)
    p_from: wp.array(dtype=wp.vec3),  # (2E,) [m] target at the frame start
    p_to: wp.array(dtype=wp.vec3),  # (2E,) [m] target at the frame end
    alpha: float,
    inv_frame_dt: float,
):
    """Place held corners at the interpolated target with the frame's velocity."""
    i = wp.tid()
    if pin_held[i] == 0:
        return
    p = pin_idx[i]
    q[p] = p_from[i] + alpha * (p_to[i] - p_from[i])
    qd[p] = (p_to[i] - p_from[i]) * inv_frame_dt


@wp.kernel
def damp(qd: wp.array(dtype=wp.vec3), flags: wp.array(dtype=wp.int32), factor: wp.array(dtype=float)):
    """Velocity damping of active particles: v <- v * factor, exp(-damping dt) of the particle's env."""
    i = wp.tid()
    if flags[i] & 1:
        qd[i] = qd[i] * factor[i]


@wp.kernel
def aero(
    q: wp.array(dtype=wp.vec3),
    qd: wp.array(dtype=wp.vec3),
    tris: wp.array2d(dtype=wp.int32),
    k_drag: float,
    k_lift: float,
    f: wp.array(dtype=wp.vec3),
):
    """The XPBD backend's air model (``aero_vertex_force``), one thread per triangle, atomically summed."""
    t = wp.tid()
    i, j, k = tris[t, 0], tris[t, 1], tris[t, 2]
    fi = aero_vertex_force(q[i], q[j], q[k], qd[i], qd[j], qd[k], k_drag, k_lift)
    wp.atomic_add(f, i, fi)
    wp.atomic_add(f, j, fi)
    wp.atomic_add(f, k, fi)

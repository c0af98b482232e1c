"""Per-env episode bookkeeping as Warp kernels (``BlockXpbdCloth.run_episode``).

Why kernels: FlingEnv's per-frame host work (open env e's grippers at its own frame, take the four
corners, keep env e's terminal state at its own end frame) must live inside the episode's captured
graph. Each kernel reads the frame-dependent choices (release and end frames) from device arrays,
so one capture serves every episode of the same length; only ``frame`` is baked into a launch.
"""

from __future__ import annotations

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel(enable_backward=False)
def release_at_kernel(
    release_at: wp.array(dtype=int),  # (E,) frame before which env e opens both grippers
    frame: int,
    held: wp.array(dtype=int),  # (E*2,)
    w: wp.array(dtype=float),  # (E*n_max,) [1/kg], held corners 0
    inv_mass: wp.array(dtype=float),  # (E*n_max,) [1/kg] free inverse masses
    cols: int,
    n_max: int,
):
    """Open both grippers of env ``tid`` if this is its release frame (``set_grasped(False)``)."""
    e = wp.tid()
    if release_at[e] != frame:
        return
    for k in range(2):
        held[2 * e + k] = 0
        i = e * n_max + k * (cols - 1)
        w[i] = inv_mass[i]


@wp.kernel(enable_backward=False)
def corners_kernel(
    x: wp.array(dtype=wp.vec3),  # (E*n_max,) [m] world
    corner_idx: wp.array(dtype=int),  # (E*4,) local corner indices (``corner_indices``)
    frame: int,
    n_max: int,
    corners: wp.array(dtype=wp.vec3),  # (F*E*4,) [m] world, frame-major
):
    """Corner ``tid % 4`` of env ``tid // 4`` at this frame (one thread per corner)."""
    j = wp.tid()
    e = j // 4
    corners[frame * wp.int32(corner_idx.shape[0]) + j] = x[e * n_max + corner_idx[j]]


@wp.kernel(enable_backward=False)
def final_kernel(
    x: wp.array(dtype=wp.vec3),  # (E*n_max,) [m] world
    flags: wp.array(dtype=int),  # (E,) divergence flags
    end_at: wp.array(dtype=int),  # (E,) frame whose state is env e's terminal one
    frame: int,
    n_max: int,
    final_x: wp.array(dtype=wp.vec3),  # (E*n_max,) [m] terminal positions
    final_flag: wp.array(dtype=int),  # (E,) divergence at the end frame
):
    """Keep particle ``tid``'s position (and its env's flag) if this is its env's end frame, then
    freeze the env (flag it: the frame kernels skip it), as FlingEnv's per-frame loop does."""
    i = wp.tid()
    e = i // n_max
    if end_at[e] != frame:
        return
    final_x[i] = x[i]
    if i - e * n_max == 0:
        final_flag[e] = flags[e]
        flags[e] = 1

"""numba sweeps of the CPU cloth path: ``xpbd.constraints`` and the aero force over blocks of envs.

Why this layout: Warp's CPU code is scalar and single-threaded, one env after the other. Here envs are
grouped in blocks of ``LANES``, stored structure-of-arrays with the env (lane) index last, e.g.
``x: (3, N, LANES)``, so each projection of the Warp kernel's sequential Gauss-Seidel sweep is one
vector operation across the block's envs (``simd``): every lane runs the same constraint at the
same time on its own cloth. Envs with fewer rows run the block's longest loops with the constraints
that touch their padding rows masked (selects, no branches), so each env sees exactly the Warp
kernel's float32 operations in the same order and the results are bitwise equal.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from clothfling.sim.xpbd.numba.simd import LANES, aero_live, aero_simd, project_live, project_simd

JIT = {"cache": True, "error_model": "numpy", "boundscheck": False, "nogil": True}
"""numba options of every kernel: compiles cached on disk (a second process loads them); numpy's
error model (x / 0 = inf, no Python checks); the GIL released so threads step disjoint blocks."""

F0, F1 = np.float32(0.0), np.float32(1.0)
EPS_AREA = np.float32(1.0e-12)
"""Warp kernels' 1e-12 guard on triangle normals and slide lengths (float32)."""

LAM_ACC, LAM_FRESH, LAM_NONE = 0, 1, 2
"""Multiplier modes, as ``xpbd.constraints.LAM_*``: accumulate, start from 0, keep none."""

WAVE, SKEW = 4, 2
"""``structural``'s wavefront: rows in flight, and the lag of each row behind the one above (columns)."""

__all__ = ["EPS_AREA", "F0", "F1", "JIT", "LANES", "aero", "constraints", "fmin", "live_rows"]


@njit(inline="always", **JIT)
def fmin(a, b):
    """Warp's host ``min``: the non-NaN argument if exactly one is NaN."""
    return a if a <= b else (b if b == b else a)


@njit(**JIT)
def live_rows(rows):
    """The fewest rows of a live lane of rows (L,) (0 if none): below it every live lane has the row,
    so the projections there need no row mask (``project``)."""
    least = 0
    for lan in range(rows.shape[0]):
        if rows[lan] > 0 and (least == 0 or rows[lan] < least):
            least = rows[lan]
    return least


@njit(inline="always", **JIT)
def project(x, w, lam, geo, rows, slot, i, j, rest_row, alpha_t, mode, need, full):
    """``project_simd``, or ``project_live`` (no row mask) where need < full (``live_rows``): the same
    values in every live lane."""
    if need < full:
        project_live(x, w, lam, geo, rows, slot, i, j, rest_row, alpha_t, mode, need)
    else:
        project_simd(x, w, lam, geo, rows, slot, i, j, rest_row, alpha_t, mode, need)


@njit(**JIT)
def colour_h(x, w, lam, slot, rows_max, cols, span, first, geo, rest, alpha_t, mode, rows, full):
    """Along-row constraints (c, c + span) of one colour, as ``xpbd.constraints._colour_h``."""
    for r in range(rows_max):
        for c0 in range(first, cols - span, 2 * span):
            for c in range(c0, min(c0 + span, cols - span)):
                i = r * cols + c
                project(x, w, lam, geo, rows, slot, i, i + span, rest, alpha_t, mode, r, full)


@njit(**JIT)
def colour_v(x, w, lam, slot, rows_max, cols, span, first, geo, rest, alpha_t, mode, rows, full):
    """Along-column constraints (r, r + span) of one colour, as ``xpbd.constraints._colour_v``."""
    for r0 in range(first, rows_max - span, 2 * span):
        for r in range(r0, min(r0 + span, rows_max - span)):
            for c in range(cols):
                i = r * cols + c
                project(x, w, lam, geo, rows, slot, i, i + span * cols, rest, alpha_t, mode, r + span, full)


@njit(**JIT)
def colour_shear(x, w, lam, rows_max, cols, pr, pc, geo, alpha_t, mode, rows, full):
    """Both diagonals of the cells of row parity pr and column parity pc, as ``_colour_shear``."""
    for r in range(pr, rows_max - 1, 2):
        for c in range(pc, cols - 1, 2):
            i = r * cols + c
            project(x, w, lam, geo, rows, 2, i, i + cols + 1, 4, alpha_t, mode, r + 1, full)
            project(x, w, lam, geo, rows, 3, i + 1, i + cols, 4, alpha_t, mode, r + 1, full)


@njit(**JIT)
def structural(x, w, lam, rows_max, cols, geo, a_stretch, mode, rows, full):
    """The row-major structural sweep, right then lower edge of every particle: it carries the tension
    down from the grasped edge within one sweep (``xpbd.constraints.constraints_env``).

    Each projection waits for the previous one's result (they share a particle), so row-major order
    is one long chain of sqrt and divisions, latency-bound. Emitted as a wavefront instead: ``WAVE``
    rows at a time, each row ``SKEW`` columns behind the one above, so that their chains overlap.
    Particle (r, c)'s edges share particles only with those of (r, c +- 1), (r - 1, c) and
    (r - 1, c + 1), and all of these keep their row-major order, so the result is bitwise the same.
    """
    for r0 in range(0, rows_max, WAVE):
        r1 = min(r0 + WAVE, rows_max)
        for t in range(cols + SKEW * (r1 - r0 - 1)):
            for r in range(r0, r1):
                c = t - SKEW * (r - r0)
                if c < 0 or c >= cols:
                    continue
                i = r * cols + c
                if c + 1 < cols:
                    project(x, w, lam, geo, rows, 0, i, i + 1, 0, a_stretch, mode, r, full)
                if r + 1 < rows_max:
                    project(x, w, lam, geo, rows, 1, i, i + cols, 1, a_stretch, mode, r + 1, full)


@njit(**JIT)
def constraints(x, w, lam, rows_max, cols, geo, p, sweep, rows, mat):
    """Gauss-Seidel sweep ``sweep`` of a substep, in ``xpbd.constraints.constraints_env``'s order.

    x (3, N, L) [m]; w (N, L) [1/kg]; lam (6, N, L); geo (5, L) [m]: dx, dy, 2 dx, 2 dy, diagonal;
    rows (L,) rows per lane (0: skip the lane); p: ``FrameParams`` (numba scalars); mat (4, L)
    each lane's kernel material (``materials.KERNEL_FIELDS``: shear and bend alpha-tilde first).
    """
    stretch_passes, bend_once, stretch_rigid = p.stretch_passes, p.bend_once, p.stretch_rigid
    a_stretch, a_shear, a_bend = p.a_stretch, mat[0], mat[1]
    mode = LAM_FRESH if sweep == 0 else LAM_ACC
    full = live_rows(rows)
    if sweep == 0 or bend_once == 0:
        b_mode = LAM_NONE if bend_once != 0 else mode
        for first in range(2):
            colour_h(x, w, lam, 4, rows_max, cols, 2, 2 * first, geo, 2, a_bend, b_mode, rows, full)
        for first in range(2):
            colour_v(x, w, lam, 5, rows_max, cols, 2, 2 * first, geo, 3, a_bend, b_mode, rows, full)
    for k in range(4):
        colour_shear(x, w, lam, rows_max, cols, k // 2, k % 2, geo, a_shear, mode, rows, full)
    for rep in range(stretch_passes):
        s_mode = LAM_NONE
        if stretch_rigid == 0:
            s_mode = LAM_FRESH if (sweep == 0 and rep == 0) else LAM_ACC
        structural(x, w, lam, rows_max, cols, geo, a_stretch, s_mode, rows, full)


@njit(**JIT)
def aero(x, v, f, rows_max, cols, k_drag, k_lift, rows):
    """Air force f (3, N, LANES) [N] over the two triangles of every grid cell (``_aero_env``)."""
    f[:, : rows_max * cols] = F0
    full = live_rows(rows)
    for r in range(rows_max - 1):
        for c in range(cols - 1):
            i00 = r * cols + c
            aero_tri(x, v, f, rows, i00, i00 + cols, i00 + cols + 1, r + 1, k_drag, k_lift, full)
            aero_tri(x, v, f, rows, i00, i00 + cols + 1, i00 + 1, r + 1, k_drag, k_lift, full)


@njit(inline="always", **JIT)
def aero_tri(x, v, f, rows, i0, i1, i2, need, k_drag, k_lift, full):
    """``aero_simd``, or ``aero_live`` (no row mask) where need < full, as ``project``."""
    if need < full:
        aero_live(x, v, f, rows, i0, i1, i2, need, k_drag, k_lift)
    else:
        aero_simd(x, v, f, rows, i0, i1, i2, need, k_drag, k_lift)

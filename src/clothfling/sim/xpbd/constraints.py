"""The XPBD distance constraints of the grid cloth, swept colour by colour within one env.

Shared by the env-thread (``xpbd.warp.kernels``) and block (``xpbd.block``) kernels; see
``xpbd.warp.kernels`` for the layout and the XPBD-proper multiplier scheme.
"""

from __future__ import annotations

from typing import Any

import warp as wp

# forward only: no adjoints to compile (halves the first-use compile time)
wp.set_module_options({"enable_backward": False})

LAM_SLOTS = 6
"""Multipliers per particle slot: stretch along row, along column, the cell's two diagonals, bend
along row, along column."""


LAM_ACC = wp.constant(0)
"""``_project`` mode: load the constraint's multiplier and store the sum (a later sweep)."""
LAM_FRESH = wp.constant(1)
"""``_project`` mode: the multiplier starts at 0 (the substep's first sweep), so no reset pass."""
LAM_NONE = wp.constant(2)
"""``_project`` mode: no multiplier kept, for near-rigid constraints (``shortcuts.NEAR_RIGID``)."""


@wp.func
def _project(
    x: Any,
    w: Any,
    lam: Any,
    slot: int,
    i: int,
    j: int,
    rest: float,
    alpha_t: float,
    mode: int,
):
    """One XPBD distance-constraint projection; ``lam[slot]`` accumulates its multiplier (``mode``).

    d_lambda = (-C - alpha_t * lambda) / (w_i + w_j + alpha_t). Each array element is loaded once into
    a register (Warp cannot assume x[i] and x[j] do not alias). Generic in the array types (``Any``), so
    the block-per-env kernels (``xpbd.block.kernels``) share it.
    """
    wi = w[i]
    wj = w[j]
    wsum = wi + wj
    xi = x[i]
    xj = x[j]
    d = xi - xj
    length = wp.length(d)
    lam0 = wp.float32(0.0)
    if mode == LAM_ACC:
        lam0 = lam[slot]
    d_lam = wp.float32(0.0)
    if wsum > 0.0 and length > 1.0e-9:
        den = wsum + alpha_t
        num = (rest - length) - alpha_t * lam0
        d_lam = num / den
        corr = (num / (den * length)) * d
        x[i] = xi + wi * corr
        x[j] = xj - wj * corr
    if mode != LAM_NONE:
        lam[slot] = lam0 + d_lam


@wp.func
def _colour_h(
    x: wp.array(dtype=wp.vec3),
    w: wp.array(dtype=float),
    lam: wp.array(dtype=float),
    slot: int,
    base: int,
    rows: int,
    cols: int,
    span: int,
    first: int,
    rest: float,
    alpha_t: float,
    mode: int,
):
    """One colour of along-row constraints (c, c + span) with c in first, first + 1 .. (blocks of span)."""
    for r in range(rows):
        for c0 in range(first, cols - span, 2 * span):
            for c in range(c0, wp.min(c0 + span, cols - span)):
                i = base + r * cols + c
                _project(x, w, lam, i * LAM_SLOTS + slot, i, i + span, rest, alpha_t, mode)


@wp.func
def _colour_v(
    x: wp.array(dtype=wp.vec3),
    w: wp.array(dtype=float),
    lam: wp.array(dtype=float),
    slot: int,
    base: int,
    rows: int,
    cols: int,
    span: int,
    first: int,
    rest: float,
    alpha_t: float,
    mode: int,
):
    """One colour of along-column constraints (r, r + span), rows in blocks of span like ``_colour_h``."""
    for r0 in range(first, rows - span, 2 * span):
        for r in range(r0, wp.min(r0 + span, rows - span)):
            for c in range(cols):
                i = base + r * cols + c
                _project(x, w, lam, i * LAM_SLOTS + slot, i, i + span * cols, rest, alpha_t, mode)


@wp.func
def _colour_shear(
    x: wp.array(dtype=wp.vec3),
    w: wp.array(dtype=float),
    lam: wp.array(dtype=float),
    base: int,
    rows: int,
    cols: int,
    pr: int,
    pc: int,
    rest: float,
    alpha_t: float,
    mode: int,
):
    """Both diagonals of the cells with row parity pr and column parity pc (they share no particle)."""
    for r in range(pr, rows - 1, 2):
        for c in range(pc, cols - 1, 2):
            i = base + r * cols + c
            _project(x, w, lam, i * LAM_SLOTS + 2, i, i + cols + 1, rest, alpha_t, mode)
            _project(x, w, lam, i * LAM_SLOTS + 3, i + 1, i + cols, rest, alpha_t, mode)


@wp.func
def constraints_env(
    x: wp.array(dtype=wp.vec3),
    w: wp.array(dtype=float),
    lam: wp.array(dtype=float),
    base: int,
    rows: int,
    cols: int,
    dx: float,
    dy: float,
    a_stretch: float,
    a_shear: float,
    a_bend: float,
    stretch_passes: int,
    sweep: int,
    bend_once: int,
    stretch_rigid: int,
):
    """Gauss-Seidel sweep ``sweep`` of a substep: bending and shear colour by colour, then structural.

    Within a colour no two constraints share a particle, so consecutive projections are independent
    and the CPU overlaps them (a row-major chain waits on each previous sqrt: 7 against 17 ns per
    projection in isolation). The stiff structural edges go last and row-major, which carries the
    tension down from the grasped edge within one sweep. Measured on the swung 0.7 m cloth (peak
    stretch, s per sim-s per env at 8 envs, same process): all row-major 4.0 %, 0.061; all colours
    5.5 %, 0.052; all colours + a second structural pass 3.1 %, 0.067; this hybrid 3.9 %, 0.055.
    ``stretch_passes`` repeats the structural sweep. ``bend_once`` projects bending in the first
    sweep only and ``stretch_rigid`` keeps no structural multiplier (``sim.xpbd.shortcuts.xpbd_shortcuts``).
    """
    mode = LAM_ACC
    if sweep == 0:
        mode = LAM_FRESH
    if sweep == 0 or bend_once == 0:
        b_mode = mode
        if bend_once != 0:
            b_mode = LAM_NONE
        for first in range(2):
            _colour_h(x, w, lam, 4, base, rows, cols, 2, 2 * first, 2.0 * dx, a_bend, b_mode)
        for first in range(2):
            _colour_v(x, w, lam, 5, base, rows, cols, 2, 2 * first, 2.0 * dy, a_bend, b_mode)
    diag = wp.sqrt(dx * dx + dy * dy)
    for k in range(4):
        _colour_shear(x, w, lam, base, rows, cols, k // 2, k % 2, diag, a_shear, mode)
    for rep in range(stretch_passes):
        s_mode = LAM_NONE
        if stretch_rigid == 0:
            s_mode = LAM_ACC
            if sweep == 0 and rep == 0:
                s_mode = LAM_FRESH
        for r in range(rows):
            for c in range(cols):
                i = base + r * cols + c
                if c + 1 < cols:
                    _project(x, w, lam, i * LAM_SLOTS, i, i + 1, dx, a_stretch, s_mode)
                if r + 1 < rows:
                    _project(x, w, lam, i * LAM_SLOTS + 1, i, i + cols, dy, a_stretch, s_mode)

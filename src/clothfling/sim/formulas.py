"""The formulas every cloth path shares, each defined once, in plain Python and numpy.

Why one place: the Warp kernels (``sim.warp_funcs``), the numba LLVM of the CPU path
(``sim.xpbd.numba``) and the host code of every backend evaluate these; each copy is tested bitwise
against the definition here (tests/sim/test_formulas.py), so a change to a formula is made here and in
the kernels that the test names, nowhere else. The air coefficients 1/2 rho C themselves come from
``ClothCfg.air_coefficients`` (config), the one place that reads ``cloth.air``.
"""

from __future__ import annotations

import math

import numpy as np

from clothfling.config import ClothCfg


def rows_for_length(length: float, spacing: float) -> int:
    """Rows of a cloth of ``length`` [m] at target ``spacing`` [m] (>= 3 so bending exists); also the
    columns across the width. Every backend's grid comes from it."""
    return max(3, round(length / spacing) + 1)


def alpha_tilde(compliance: float, dt: float) -> float:
    """XPBD alpha-tilde = compliance / dt^2 of a constraint of ``compliance`` [m/N] at substep ``dt`` [s]."""
    return compliance / dt**2


def velocity_decay(damping: float, dt: float) -> float:
    """Per-substep velocity factor exp(-damping dt) of ``damping`` [1/s] at substep ``dt`` [s]."""
    return math.exp(-damping * dt)


CELL_SLACK = 0.525
"""Pair search: the farthest a point of a deformed grid quad lies from its centroid, per (dx + dy):
|corner - centroid| = |3 c0 - c1 - c2 - c3| / 4 <= (dx + (dx + dy) + dy) / 4 along grid edges (the
diagonals are soft), plus 5 % for stretched edges."""


def pair_search(cloth: ClothCfg, cols: int, rows_max: int) -> tuple[float, float]:
    """(reach, cell) [m] of the self-contact pair search: a pair is kept within ``reach`` of a triangle;
    the hash grid's cell is the widest query radius (``query_radius``) any env's row spacing gives."""
    reach = cloth.thickness + cloth.self_contact_margin
    cell = reach + CELL_SLACK * (cloth.width / (cols - 1) + cloth.length_max / (rows_max - 1))
    return reach, cell


def query_radius(reach: np.ndarray, dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
    """float32 radius [m] around a particle within which a cell centre's quad may hold a contact
    triangle: reach + CELL_SLACK (dx + dy), for rest spacings dx, dy [m] (the kernels' float32 order)."""
    f32 = np.float32
    return f32(reach) + f32(CELL_SLACK) * (f32(dx) + f32(dy))


def _norm(a: np.ndarray) -> np.ndarray:
    """sqrt(a0 a0 + a1 a1 + a2 a2) over the last axis, Warp's ``length`` order."""
    return np.sqrt((a[..., 0] * a[..., 0] + a[..., 1] * a[..., 1]) + a[..., 2] * a[..., 2])


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a0 b0 + a1 b1 + a2 b2 over the last axis, Warp's ``dot`` order."""
    return (a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]) + a[..., 2] * b[..., 2]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Warp's ``cross`` over the last axis."""
    c0 = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    c1 = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    c2 = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return np.stack([c0, c1, c2], -1)


def aero_vertex_force(x0, x1, x2, v0, v1, v2, k_drag: float, k_lift: float) -> np.ndarray:
    """(T, 3) float32 [N] air force on each vertex of triangles (x0, x1, x2) (T, 3) [m] moving at
    (v0, v1, v2) (T, 3) [m/s]: the air model of every backend.

    Drag on the normal relative velocity and lift across it, as in FleX/PhysX cloth, 1/3 per vertex;
    k_drag = rho C_d / 2, k_lift = rho C_l / 2 [kg/m^3] (``ClothCfg.air_coefficients``). Both terms are
    even in the normal's sign, so the winding does not matter. Still air: v_rel = v. Zero for a
    collapsed triangle (|n| <= 1e-12) or still air (|v| <= 1e-9). float32, in the kernels' order.
    """
    f32 = np.float32
    x0, x1, x2, v0, v1, v2 = (np.asarray(a, f32) for a in (x0, x1, x2, v0, v1, v2))
    kd, kl = f32(k_drag), f32(k_lift)
    with np.errstate(divide="ignore", invalid="ignore"):
        nrm = _cross(x1 - x0, x2 - x0)
        n_len = _norm(nrm)
        vr = ((v0 + v1) + v2) / f32(3.0)
        speed = _norm(vr)
        area = f32(0.5) * n_len
        n = nrm / n_len[..., None]
        vn = _dot(vr, n)
        vhat = vr / speed[..., None]
        cos_a = vn / speed
        drag = ((((-kd) * area) * speed) * vn)[..., None] * n
        lift = (((((-kl) * area) * speed) * speed) * cos_a)[..., None] * (n - cos_a[..., None] * vhat)
        fi = (drag + lift) / f32(3.0)
    ok = (n_len > f32(1.0e-12)) & (speed > f32(1.0e-9))
    return np.where(ok[..., None], fi, f32(0.0)).astype(f32)

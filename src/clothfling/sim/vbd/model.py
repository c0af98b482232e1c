"""Building VBD's Newton model of a grid cloth: constitutive models, springs, colouring, grid layout.

Parameters from ``ClothCfg`` (metres, Newton defaults never used). Two constitutive models
(``sim.vbd_material``):

- ``springs`` (default): the XPBD backend's model as Newton springs, k = 1 / compliance: structural
  (edges), shear (both cell diagonals) and skip-one bending, with the membrane and dihedral bending
  off. This is woven cloth: stiff along the threads, soft in shear (Kawabata shear rigidity of cotton
  ~0.5-2 gf/(cm deg), i.e. ~30-110 N/m per radian; our shear springs give ~200 N/m), so the sheet
  drapes in double curvature. The structural stiffness is capped at ``MAX_SPRING_KE`` = 1e4 N/m,
  within woven cotton's tensile stiffness (~1e3-1e4 N/m). Measured on the fast fling: 1e3 and 1e4
  both peak near 12 % stretch (VBD's 5 iterations, not the spring, bound it), while 1e5 ran over 2.3x
  slower (stopped after 14 CPU-min for 6 envs, against 6.2 for 1e3).
  Newton's ``color()`` ignores springs, so the 9-colour grid colouring ``grid_colouring`` is used;
- ``neo-hookean``: Newton's isotropic membrane with dihedral bending. Young's modulus
  E = min(1 / stretch_compliance, ``MAX_MEMBRANE_KE``) [N/m] with Poisson ratio ``POISSON`` gives
  ``tri_ke`` = mu = E / (2 (1 + nu)) and ``tri_ka`` = lambda = E nu / (1 - nu^2); bending
  ``edge_ke = k_b h theta_ref^2 / 16`` (k_b = 1 / bend_compliance) matches the skip-one spring energy
  k_b h^2 theta^4 / 32 at a hinge angle ``theta_ref`` = 20 deg. An isotropic membrane has no soft
  shear: mu = 3.8e5 N/m is ~4 orders of magnitude above cotton, which makes a paper-like sheet that
  buckles into sharp folds instead of draping. Measured on the slow lay-down of a 0.575 m cloth:
  coverage 0.58 against 1.00 for ``springs`` and for XPBD; the fast fling peaks at 35 % stretch.
  Kept as a material-model sensitivity check. (A soft mu with a stiff lambda only preserves area
  and lets edges stretch 2x; ``MAX_MEMBRANE_KE`` exists because VBD at 8 substeps x 5 iterations does
  not converge for stiffer membranes.)
"""

from __future__ import annotations

import math

import numpy as np
import torch
import warp as wp

from clothfling.config import ClothCfg, ConfigError
from clothfling.sim.formulas import rows_for_length

THETA_REF = math.radians(20.0)
"""Hinge angle at which the VBD dihedral bending energy matches the XPBD skip-one spring [rad]."""
MAX_MEMBRANE_KE = 1.0e6
"""Cap on the VBD membrane stiffness [N/m] (see the module docstring)."""
MAX_SPRING_KE = 1.0e4
"""Cap on the VBD structural spring stiffness [N/m] (see the module docstring)."""
POISSON = 0.3
"""Poisson ratio of the isotropic VBD membrane [1]."""


def membrane_params(cloth: ClothCfg, material: str) -> tuple[float, float, float]:
    """(tri_ke, tri_ka, edge_ke) of Newton's membrane and dihedral bending; all 0 for ``springs``."""
    if material == "springs":
        return 0.0, 0.0, 0.0
    young = min(1.0 / max(cloth.stretch_compliance, 1e-12), MAX_MEMBRANE_KE)  # [N/m]
    mu = young / (2.0 * (1.0 + POISSON))
    lam = young * POISSON / (1.0 - POISSON**2)
    k_bend = 1.0 / max(cloth.bend_compliance, 1e-12)
    return mu, lam, k_bend * cloth.spacing * THETA_REF**2 / 16.0


def spring_pairs(rows: int, cols: int) -> list[tuple[np.ndarray, str]]:
    """Local particle pairs (K, 2) of the XPBD backend's constraints, each with its kind."""
    idx = np.arange(rows * cols).reshape(rows, cols)
    pair = lambda a, b: np.stack([a.reshape(-1), b.reshape(-1)], 1)  # noqa: E731
    return [
        (pair(idx[:, :-1], idx[:, 1:]), "stretch"),
        (pair(idx[:-1, :], idx[1:, :]), "stretch"),
        (pair(idx[:-1, :-1], idx[1:, 1:]), "shear"),
        (pair(idx[:-1, 1:], idx[1:, :-1]), "shear"),
        (pair(idx[:, :-2], idx[:, 2:]), "bend"),
        (pair(idx[:-2, :], idx[2:, :]), "bend"),
    ]


def add_springs(builder, start: int, rows: int, cols: int, cloth: ClothCfg) -> None:
    """The XPBD backend's structural, shear and skip-one springs as Newton springs (k = 1 / compliance)."""
    ke = {
        "stretch": min(1.0 / max(cloth.stretch_compliance, 1e-12), MAX_SPRING_KE),
        "shear": 1.0 / max(cloth.shear_compliance, 1e-12),
        "bend": 1.0 / max(cloth.bend_compliance, 1e-12),
    }
    for pairs, kind in spring_pairs(rows, cols):
        for i, j in pairs.tolist():
            builder.add_spring(start + i, start + j, ke[kind], 0.0, 0.0)


def grid_colouring(num_envs: int, rows_max: int, cols: int) -> list[np.ndarray]:
    """9 particle colours (row mod 3, col mod 3): no spring, triangle or hinge joins two of one colour.

    Newton's ``color()`` ignores springs; neighbours at grid offsets up to 2 along a row or column and
    1 diagonally always differ in row or column modulo 3.
    """
    local = np.arange(rows_max * cols)
    colour = 3 * ((local // cols) % 3) + (local % cols) % 3  # (n_max,)
    glob = np.arange(num_envs * rows_max * cols)
    colour_all = np.tile(colour, num_envs)
    return [glob[colour_all == c] for c in range(9)]


def grid_shape(cloth: ClothCfg, lengths: torch.Tensor) -> tuple[int, torch.Tensor, int]:
    """cols, rows (E,) int64 and rows_max for a cloth config and per-env lengths (E,) [m]."""
    lengths = lengths.detach().cpu().double()
    if lengths.ndim != 1 or bool(
        ((lengths < cloth.length_min - 1e-6) | (lengths > cloth.length_max + 1e-6)).any()
    ):
        allowed = f"[{cloth.length_min:g}, {cloth.length_max:g}] m"
        raise ConfigError(f"lengths must be a 1-D tensor in {allowed}; got {lengths.tolist()}")
    cols = rows_for_length(cloth.width, cloth.spacing)
    rows = [rows_for_length(x, cloth.spacing) for x in lengths.tolist()]
    return cols, torch.tensor(rows, dtype=torch.int64), rows_for_length(cloth.length_max, cloth.spacing)


def cloth_rotation(g0: np.ndarray, g1: np.ndarray) -> wp.quat:
    """Rotation taking the grid's local x to the grasped edge direction and local y to -z."""
    ex = g1 - g0
    ex[2] = 0.0
    norm = np.linalg.norm(ex)
    ex = np.array([0.0, 1.0, 0.0]) if norm < 1e-9 else ex / norm
    ey = np.array([0.0, 0.0, -1.0])
    ez = np.cross(ex, ey)
    m = np.stack([ex, ey, ez], axis=1)  # columns are the local axes in world
    return wp.quat_from_matrix(wp.mat33(*m.reshape(-1).tolist()))


def lumped_masses(rows: int, cols: int, cell_x: float, cell_y: float, density: float) -> np.ndarray:
    """(rows*cols,) [kg]: each particle carries a quarter of each adjacent cell."""
    wx = np.full(cols, 1.0)
    wx[[0, -1]] = 0.5
    wy = np.full(rows, 1.0)
    wy[[0, -1]] = 0.5
    return (np.outer(wy, wx) * cell_x * cell_y * density).reshape(-1)


def structural_edges(rows_max: int, cols: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(K, 2) int64 local particle pairs of all padded structural edges and (K,) int64 their row."""
    r, c = torch.meshgrid(torch.arange(rows_max), torch.arange(cols), indexing="ij")
    idx = r * cols + c
    horiz = torch.stack([idx[:, :-1].reshape(-1), idx[:, 1:].reshape(-1)], 1)
    vert = torch.stack([idx[:-1, :].reshape(-1), idx[1:, :].reshape(-1)], 1)
    pairs = torch.cat([horiz, vert], 0)
    last_row = torch.cat([r[:, 1:].reshape(-1), r[1:, :].reshape(-1)], 0)  # deepest row the edge touches
    return pairs, last_row

"""Shape measures of a triangulated cloth: triangle areas and how much of it lies upside down.

Orientation convention ("up"): ``sim.base.grid_triangles`` winds every triangle so that the cloth laid
flat as after a good fling -- row 0 (grasped edge) at small x, rows increasing toward +x, col 0 at
y = -W/2 -- has its right-handed normal (v1 - v0) x (v2 - v0) along +z. A triangle whose normal points
down (n_z < 0) is flipped: that part of the cloth lies upside down.
"""

from __future__ import annotations

import torch


def check_mesh(vertices: torch.Tensor, triangles: torch.Tensor) -> None:
    """Clear errors for bad shapes and out-of-range triangle indices (Warp would read out of bounds)."""
    if vertices.ndim != 3 or vertices.shape[2] != 3:
        raise ValueError(f"vertices must be (E, N, 3) [m]; got shape {tuple(vertices.shape)}")
    if triangles.ndim != 2 or triangles.shape[1] != 3:
        raise ValueError(f"triangles must be (F, 3) int; got shape {tuple(triangles.shape)}")
    if triangles.dtype.is_floating_point or triangles.dtype == torch.bool:
        raise ValueError(f"triangles must be an integer tensor; got {triangles.dtype}")
    n = vertices.shape[1]
    if triangles.numel() and (int(triangles.min()) < 0 or int(triangles.max()) >= n):
        raise ValueError(f"triangles indices must lie in [0, {n - 1}] (N = vertices.shape[1])")


def _normals(vertices: torch.Tensor, triangles: torch.Tensor) -> torch.Tensor:
    """(E, F, 3) [m^2] un-normalised triangle normals (v1 - v0) x (v2 - v0); |n| = twice the area."""
    check_mesh(vertices, triangles)
    t = triangles.to(device=vertices.device, dtype=torch.long)  # (F, 3)
    v0, v1, v2 = vertices[:, t[:, 0]], vertices[:, t[:, 1]], vertices[:, t[:, 2]]  # (E, F, 3) [m]
    return torch.linalg.cross(v1 - v0, v2 - v0, dim=-1)


def triangle_areas(
    vertices: torch.Tensor, triangles: torch.Tensor, *, projected: bool = False
) -> torch.Tensor:
    """(E, F) [m^2] triangle areas in 3-D, or of their top-down projection if ``projected``."""
    n = _normals(vertices, triangles)  # (E, F, 3)
    a = n[..., 2].abs() if projected else torch.linalg.vector_norm(n, dim=-1)
    return 0.5 * torch.nan_to_num(a, nan=0.0, posinf=0.0, neginf=0.0)


def flipped_fraction(vertices: torch.Tensor, triangles: torch.Tensor) -> torch.Tensor:
    """(E,) share of the cloth's (3-D) area whose normal points down (n_z < 0): the cloth lies upside down.

    'Up' is the winding of ``grid_triangles`` for the cloth laid flat as after a good fling (module
    docstring). Zero-area triangles weigh nothing; an env with no area gives 0.
    """
    n = _normals(vertices, triangles)  # (E, F, 3)
    area = 0.5 * torch.nan_to_num(torch.linalg.vector_norm(n, dim=-1), nan=0.0, posinf=0.0)  # (E, F)
    down = (n[..., 2] < 0).to(area.dtype)  # (E, F)
    total = area.sum(dim=1)  # (E,) [m^2]
    return torch.where(total > 0, (area * down).sum(dim=1) / total.clamp_min(1e-30), torch.zeros_like(total))

"""The cloth-backend interface shared by the XPBD (default) and Newton VBD backends.

Frames and layout (both backends):
- World frame: ground plane z = 0, gravity along -z, the fling goes toward +x.
- Each env holds one rectangular grid cloth of width ``W`` (along world y) and its own length ``L_e``.
  Particles are stored padded: env ``e`` owns ``n_max = cols * rows_max`` slots; local index
  ``row * cols + col``. Row 0 is the grasped edge; col 0 lies at y = -W/2, col ``cols - 1`` at y = +W/2.
  Env ``e`` uses rows ``0 .. rows[e] - 1``; the padding rows are inactive (never integrated).
- Corners (the rewards' order): 0 = (row 0, col 0) grasped, 1 = (row 0, col cols-1) grasped,
  2 = (row rows-1, col 0) free, 3 = (row rows-1, col cols-1) free.
- The cloth is built hanging straight down from the grasped edge, whose corners sit at ``grasp_w``.

Every tensor is batched over envs with its shape in a comment; ``_w`` marks world-frame quantities.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Protocol

import torch


@dataclass
class ClothState:
    """A copy of the full per-env cloth state, for episode resets without re-simulating."""

    positions: torch.Tensor  # (E, n_max, 3) [m] world
    velocities: torch.Tensor  # (E, n_max, 3) [m/s] world
    grasped: torch.Tensor  # (E, 2) bool: corner 0 / corner 1 held
    grasp_w: torch.Tensor  # (E, 2, 3) [m] current grasp positions


class ClothBackend(Protocol):
    """What the task layer needs from a cloth simulator."""

    num_envs: int
    device: str
    cols: int
    rows: torch.Tensor  # (E,) int64 active rows per env
    n_max: int

    def positions(self) -> torch.Tensor:
        """(E, n_max, 3) [m] world; a zero-copy view where the backend allows it."""

    def velocities(self) -> torch.Tensor:
        """(E, n_max, 3) [m/s] world."""

    def active_mask(self) -> torch.Tensor:
        """(E, n_max) bool: real (non-padding) particles."""

    def corner_indices(self) -> torch.Tensor:
        """(E, 4) int64 local particle indices of corners 0..3."""

    def reshape(self, env_mask: torch.Tensor, lengths: torch.Tensor, grasp_w: torch.Tensor) -> None:
        """Give the envs in ``env_mask`` (E,) new lengths (E,) [m], hanging at rest-free from ``grasp_w``."""

    def step(self, grasp_w: torch.Tensor) -> None:
        """Advance one control frame; held corners move linearly to ``grasp_w`` (E, 2, 3) [m]."""

    def set_grasped(self, grasped: torch.Tensor) -> None:
        """(E, 2) bool: release (False) or hold (True) each grasped corner from the next frame on."""

    def diverged(self) -> torch.Tensor:
        """(E,) bool: NaN/Inf, runaway speed or stretch seen since the env was last restored."""

    def freeze(self, env_mask: torch.Tensor) -> None:
        """The envs in ``env_mask`` (E,) are done until restored: the backend may stop advancing them.

        What diverged() says of them stays as it was; their state after the freeze is unspecified."""

    def snapshot(self) -> ClothState:
        """A deep copy of the current state."""

    def restore(self, state: ClothState, env_mask: torch.Tensor) -> None:
        """Copy ``state`` back into the envs where ``env_mask`` (E,) is True; clears their flags."""


def grid_triangles(rows: int, cols: int, device: str | torch.device = "cpu") -> torch.Tensor:
    """(F, 3) int64 local indices of the two triangles per grid cell, F = 2 (rows-1)(cols-1)."""
    r, c = torch.meshgrid(torch.arange(rows - 1), torch.arange(cols - 1), indexing="ij")
    i00 = (r * cols + c).reshape(-1)
    i01, i10 = i00 + 1, i00 + cols
    i11 = i10 + 1
    tris = torch.cat([torch.stack([i00, i10, i11], 1), torch.stack([i00, i11, i01], 1)], 0)
    return tris.to(device)


def collapse_padding(positions: torch.Tensor, rows: torch.Tensor, cols: int) -> torch.Tensor:
    """Copy each env's last real row into its padding rows, so padding triangles have zero area.

    positions (E, n_max, 3) -> (E, n_max, 3); lets coverage and rendering share one triangle list.
    """
    e, n_max, _ = positions.shape
    rows_max = n_max // cols
    row = torch.arange(rows_max, device=positions.device).unsqueeze(0)  # (1, R)
    src_row = torch.minimum(row, (rows.to(positions.device) - 1).unsqueeze(1))  # (E, R)
    src = (src_row.unsqueeze(2) * cols + torch.arange(cols, device=positions.device)).reshape(e, n_max)
    return torch.gather(positions, 1, src.unsqueeze(2).expand(-1, -1, 3))


def flat_positions(
    rows: torch.Tensor, cols: int, n_max: int, width: float, lengths: torch.Tensor, z: float
) -> torch.Tensor:
    """(E, n_max, 3) [m] world: each cloth laid flat at height z, row 0 at x = 0, rows toward +x.

    rows (E,) int, lengths (E,) [m]; padding slots are 0. For flat-drop and sliding scenes.
    """
    e = rows.shape[0]
    out = torch.zeros(e, n_max, 3)
    for k in range(e):
        r = int(rows[k])
        rr, cc = torch.meshgrid(torch.arange(r), torch.arange(cols), indexing="ij")
        dy = float(lengths[k]) / (r - 1)
        pos = torch.stack([rr * dy, cc * width / (cols - 1) - width / 2, torch.full(rr.shape, z)], -1)
        out[k, : r * cols] = pos.reshape(-1, 3)
    return out


def split_ranges(units: int, threads: int) -> tuple[list[tuple[int, int]], ThreadPoolExecutor | None]:
    """``units`` (envs, or env blocks) in contiguous (first, count) ranges, one per thread, and the pool
    that runs them (None for one range: the caller's thread does)."""
    t = min(threads, units)
    bounds = [round(k * units / t) for k in range(t + 1)]
    ranges = [(a, b - a) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
    return ranges, (ThreadPoolExecutor(max_workers=t) if t > 1 else None)

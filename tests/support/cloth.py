"""Cloth scenes shared by the XPBD tests (``sim/``): the Warp physics suite and its numba-parity twin."""

from __future__ import annotations

import math

import torch

from clothfling.config import ClothCfg, SimCfg
from clothfling.sim.base import flat_positions
from clothfling.sim.xpbd.warp.backend import XpbdCloth

SIM = SimCfg()


def grasp(e: int, z: float = 1.0) -> torch.Tensor:
    """(E, 2, 3) [m] grasp points W apart along y at height z."""
    g = torch.zeros(e, 2, 3)
    g[:, 0, 1], g[:, 1, 1], g[:, :, 2] = -0.35, 0.35, z
    return g


def swing(k: int, e: int) -> torch.Tensor:
    """(E, 2, 3) [m] a smooth per-env swing of the grasp points (env e swings with its own phase)."""
    g = grasp(e)
    ph = torch.arange(e, dtype=torch.float32)
    s = 0.5 - 0.5 * torch.cos(2 * math.pi * (k / 120.0) + ph)
    g[:, :, 0] += 0.15 * s[:, None]
    g[:, :, 2] += 0.15 * s[:, None]
    return g


def edge_stretch(c: XpbdCloth) -> torch.Tensor:
    """(E,) max structural edge length / rest length over each env's real edges."""
    out = []
    x = c.positions().view(c.num_envs, -1, c.cols, 3)
    for e, r in enumerate(c.rows.tolist()):
        dx, dy = (float(v) for v in c._t["rest"][e])
        h = (x[e, :r, 1:] - x[e, :r, :-1]).norm(dim=-1).max() / dx
        v = (x[e, 1:r] - x[e, : r - 1]).norm(dim=-1).max() / dy
        out.append(max(float(h), float(v)))
    return torch.tensor(out)


def z_folded(cfg: ClothCfg, z0: float, cls: type = XpbdCloth) -> XpbdCloth:
    """A 0.6 m cloth (18 rows) of backend ``cls`` folded in three layers of 6 rows, one row spacing
    apart, at z0 [m].

    Fold edges are vertical, so layer 1's row 11 - r and layer 2's row 12 + r sit exactly above row r.
    """
    lengths = torch.tensor([0.6])
    c = cls(cfg, SIM, lengths, grasp(1))
    assert int(c.rows[0]) == 18
    dy = float(c._t["rest"][0, 1])
    s = c.snapshot()
    full = flat_positions(c.rows, c.cols, c.n_max, cfg.width, lengths, 0.0)  # (1, n_max, 3)
    flat = full[0, : 18 * c.cols].view(18, c.cols, 3)
    r = torch.arange(18)
    layer, pos = r // 6, r % 6
    along = torch.where(layer == 1, 5 - pos, pos).float() * dy
    flat[:, :, 0] = along[:, None]
    flat[:, :, 2] = z0 + layer[:, None].float() * dy
    s.positions = full
    s.grasped[:] = False
    c.restore(s, torch.tensor([True]))
    return c

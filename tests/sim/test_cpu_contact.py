"""The numba pair search's box path (``sim.xpbd.numba.contact.find_pairs``) against its hash-table path.

``find_pairs`` replaces Warp's 32^3 hash table by a dense table over the queried box and skips cells
beyond a proven distance bound (``reach_bound``); ``find_pairs_hashed`` walks Warp's table itself, as
the parity tests check against Warp. Here both run on states the env rarely reaches: crumpled at
random, three layers folded, slivers and collapsed cells, NaN particles, boxes wider than 32 cells
(the fallback), and must give the same pairs in the same order.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from clothfling.config import ClothCfg, SimCfg
from clothfling.sim.base import flat_positions
from clothfling.sim.xpbd.numba.backend import XpbdCpuCloth
from clothfling.sim.xpbd.numba.contact import find_pairs, find_pairs_hashed
from clothfling.sim.xpbd.numba.kernels import LANES

LENGTHS = torch.linspace(0.45, 0.7, LANES)
"""(L,) [m] one block of cloths, 14-21 rows, so lanes differ."""


def cloths() -> XpbdCpuCloth:
    """One block of 16 cloths hanging from their grasped corners."""
    g = torch.zeros(LANES, 2, 3)
    g[:, 0, 1], g[:, 1, 1], g[:, :, 2] = -0.35, 0.35, 1.0
    return XpbdCpuCloth(ClothCfg(), SimCfg(), LENGTHS, g)


def states(c: XpbdCpuCloth) -> dict[str, torch.Tensor]:
    """(E, n_max, 3) [m] named test states of c's cloths."""
    gen = torch.Generator().manual_seed(3)
    flat = flat_positions(c.rows, c.cols, c.n_max, c.cloth.width, LENGTHS, 0.004)
    out = {"flat": flat, "crumpled": flat + 0.03 * torch.randn(flat.shape, generator=gen)}
    folded = flat.clone()
    x = folded[..., 0]
    folded[..., 2] += torch.where(x > 0.2, 0.008, 0.0) + torch.where(x > 0.4, 0.008, 0.0)
    folded[..., 0] = torch.where(x > 0.2, 0.4 - x, x)
    folded[..., 0] = torch.where(x > 0.4, x - 0.4, folded[..., 0])
    out["folded"] = folded
    sliver = out["crumpled"].clone()
    sliver[:, 40:80] = sliver[:, 40:41]  # collapsed cells and degenerate triangles
    sliver[:, 100:140, 2] = 0.0
    out["sliver"] = sliver
    nan = out["folded"].clone()
    nan[::3, 50] = float("nan")
    out["nan"] = nan
    out["wide"] = 4.0 * out["crumpled"]  # > 32 cells across: Warp's table, with aliasing
    return out


def search(fn, c: XpbdCpuCloth, pos: torch.Tensor, lan: int):
    """fn's pair list (particles, triangles, sides) of lane ``lan`` of state ``pos``."""
    x = np.ascontiguousarray(pos.permute(2, 1, 0).numpy())  # (3, N, L)
    reach, inv, _ = c._search()
    tab = tuple(t[0] for t in c._tables)
    cap = 4096
    pp, ptri, pside = np.zeros(cap, np.int32), np.zeros((cap, 3), np.int32), np.zeros(cap, np.float32)
    dx, dy = (np.float32(v) for v in c._t["rest"][lan].tolist())
    rows = int(c.rows[lan])
    m, lost = fn(x, lan, 0, rows, c.cols, dx, dy, reach, inv, pp, ptri, pside, tab, np.int64(2 * lan + 8))
    return m, lost, pp[:m].copy(), ptri[:m].copy(), pside[:m].copy()


@pytest.mark.parametrize("name", ["flat", "crumpled", "folded", "sliver", "nan", "wide"])
def test_box_search_gives_the_hash_tables_pairs_in_order(name):
    c = cloths()
    pos = states(c)[name]
    total = 0
    for lan in range(LANES):
        a = search(find_pairs, c, pos, lan)
        b = search(find_pairs_hashed, c, pos, lan)
        assert a[:2] == b[:2]
        assert all(np.array_equal(u, v) for u, v in zip(a[2:], b[2:], strict=True))
        total += a[0]
    if name in ("crumpled", "folded", "sliver"):
        assert total > 100  # the comparison covered accepted pairs

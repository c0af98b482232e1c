"""Cloth simulation: the backend interface and a factory that picks the backend from ``SimCfg``."""

from __future__ import annotations

import torch

from clothfling.config import ClothCfg, SimCfg
from clothfling.sim.base import ClothBackend, ClothState, collapse_padding, grid_triangles
from clothfling.sim.materials import MATERIALS, EnvMaterials, MaterialRanges, draw_materials, material


def make_cloth(
    cloth: ClothCfg,
    sim: SimCfg,
    lengths: torch.Tensor,
    grasp_w: torch.Tensor,
    materials: EnvMaterials | None = None,
    span: EnvMaterials | None = None,
) -> ClothBackend:
    """Build the backend named by ``sim.backend`` for lengths (E,) [m] hanging from grasp_w (E, 2, 3) [m],
    with per-env ``materials`` (default: every env ``cloth``'s material) and the ``span`` (lo, hi) of
    materials any env may have (the XPBD shortcuts hold for all of it, so no env depends on its batch).

    Heavy imports stay inside the branches, so importing ``clothfling.sim`` loads no kernels.
    """
    if sim.backend == "vbd":
        from clothfling.sim.vbd.backend import VbdCloth

        return VbdCloth(cloth, sim, lengths, grasp_w, materials)
    if sim.xpbd_kernel == "block":  # the block-per-env Warp kernel, chosen explicitly on any device
        from clothfling.sim.xpbd.block.backend import BlockXpbdCloth

        return BlockXpbdCloth(cloth, sim, lengths, grasp_w, materials, span)
    if sim.device == "cpu" and sim.cpu_impl == "numba":  # the vectorised CPU path
        from clothfling.sim.xpbd.numba.backend import XpbdCpuCloth

        return XpbdCpuCloth(cloth, sim, lengths, grasp_w, materials, span)
    from clothfling.sim.xpbd.warp.backend import XpbdCloth

    return XpbdCloth(cloth, sim, lengths, grasp_w, materials, span)


__all__ = [
    "MATERIALS",
    "ClothBackend",
    "ClothState",
    "EnvMaterials",
    "MaterialRanges",
    "collapse_padding",
    "draw_materials",
    "grid_triangles",
    "make_cloth",
    "material",
]

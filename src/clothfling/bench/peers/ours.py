"""Our rows: the xpbd backend's numba and Warp CPU paths and the VBD reference, at their defaults.

They run through ``make_cloth`` (``SimCfg`` defaults: 16 substeps x 4 iterations for xpbd, VBD 8 x 5),
with air and self-contact on, as ``clothfling bench --sections cloth`` runs them.
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np
import torch

from clothfling.bench.peers.scene import PeerScene
from clothfling.config import SimCfg
from clothfling.sim import make_cloth

SIM = {
    "numba": {"backend": "xpbd", "cpu_impl": "numba"},
    "warp": {"backend": "xpbd", "cpu_impl": "warp"},
    "vbd": {"backend": "vbd"},
}
"""``SimCfg`` overrides of each of our rows."""


class OurCloth:
    """A ``ClothBackend`` of the scene behind the ``PeerSim`` interface."""

    def __init__(self, row: str, scene: PeerScene, envs: int) -> None:
        cloth_cfg = scene.cloth_cfg()
        sim = SimCfg(frame_dt=scene.frame_dt, **SIM[row])
        grasp0 = torch.as_tensor(_grasp0(scene, envs), dtype=torch.float32)
        self._cloth = make_cloth(cloth_cfg, sim, torch.full((envs,), scene.length), grasp0)
        self._envs, self._n = envs, scene.rows * scene.cols
        self.ground_offset = cloth_cfg.thickness
        keys = (
            ("substeps", "iterations", "cpu_threads")
            if sim.backend == "xpbd"
            else ("vbd_substeps", "vbd_iterations", "vbd_material", "vbd_contact_ke")
        )
        cfg = asdict(sim)
        self.settings = {
            **{k: cfg[k] for k in ("backend", "cpu_impl", *keys) if k in cfg},
            "frame_dt": sim.frame_dt,
            "cloth": {k: v for k, v in asdict(cloth_cfg).items() if k != "length_min"},
        }

    def step(self, grasp_w: np.ndarray) -> None:
        self._cloth.step(torch.as_tensor(grasp_w, dtype=torch.float32))

    def release(self) -> None:
        self._cloth.set_grasped(torch.zeros(self._envs, 2, dtype=torch.bool))

    def positions(self) -> np.ndarray:
        return self._cloth.positions()[:, : self._n].detach().cpu().double().numpy()  # (E, R*C, 3)


def _grasp0(scene: PeerScene, envs: int) -> np.ndarray:
    """(E, 2, 3) [m] the grasped corners of the rest grid."""
    x = scene.rest_grid()
    a, b = scene.grasp_corners()
    return np.broadcast_to(x[[a, b]], (envs, 2, 3)).copy()


def maker(row: str):
    """The ``drive`` builder of our row ``row``."""
    return lambda scene, envs: OurCloth(row, scene, envs)

"""The swing scene as every peer engine sees it, and the one timed loop that drives them all.

The scene is ``bench.scenes``' (``swing_mid``, ``swing_schedule``, ``PRE_SETTLE_S``): a W x L cloth at
``ClothCfg.spacing`` hangs straight down from its two grasped corners at ``HANG_Z``, held still for the
untimed hang, swung ``swing_s`` by the 1 Hz sine, released, and followed ``settle_s``. Each engine is
wrapped in a ``PeerSim`` (below); ``drive`` times only its ``step`` calls and measures every engine the
same way, from its particle positions in our grid order (row-major, row 0 the grasped edge, corners
0 and cols - 1 grasped).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Protocol

import numpy as np
import torch

from clothfling.bench.scenes import (
    HANG_Z,
    PRE_SETTLE_S,
    edge_stretch,
    grasp_from_mid,
    swing_mid,
    swing_schedule,
)
from clothfling.config import ClothCfg, CoverageCfg
from clothfling.sim import grid_triangles

JUMP_TRANSIENT_S = 0.1
"""The sine's start is a 0.94 m/s velocity jump: peak stretch skips the swing's first 0.1 s (as the
``cloth`` section's ``max_stretch_pinned``)."""
LANDED_FLAT = 0.95
"""``landed_flat``: at least this share of particles ends within the ground band."""


@dataclass(frozen=True)
class PeerScene:
    """Geometry, material and timing of the swing scene shared by every row."""

    width: float = 0.7
    """Grasped edge [m] (world y)."""
    length: float = 0.7
    """Hanging length [m]."""
    spacing: float = 0.035
    """Particle spacing [m] (ours: ``ClothCfg.spacing``)."""
    areal_density: float = 0.2
    """[kg/m^2] (ours: ``ClothCfg.areal_density``)."""
    friction: float = 0.5
    """Ground and cloth-cloth Coulomb friction (ours: ``ClothCfg.friction``)."""
    frame_dt: float = 1.0 / 120.0
    """Control frame [s]: grasp targets change once a frame."""
    hang_s: float = PRE_SETTLE_S
    """Untimed hold before the swing [s]."""
    swing_s: float = 1.0
    """Swing [s] before the release."""
    settle_s: float = 1.0
    """Followed after the release [s]."""

    @property
    def cols(self) -> int:
        return max(3, round(self.width / self.spacing) + 1)

    @property
    def rows(self) -> int:
        return max(3, round(self.length / self.spacing) + 1)

    def cloth_cfg(self) -> ClothCfg:
        """Our ``ClothCfg`` for this scene (everything else at its defaults)."""
        return ClothCfg(
            width=self.width,
            length_max=max(self.length, ClothCfg().length_min),
            spacing=self.spacing,
            areal_density=self.areal_density,
            friction=self.friction,
        )

    def rest_grid(self) -> np.ndarray:
        """(R*C, 3) [m] world: the cloth hanging straight down from grasp corner 0 at t = 0."""
        g0 = grasp_from_mid(swing_mid(0.0, 1), self.width)[0, 0].numpy().astype(np.float64)  # (3,)
        r, c = np.meshgrid(np.arange(self.rows), np.arange(self.cols), indexing="ij")
        dy, dz = self.width / (self.cols - 1), self.length / (self.rows - 1)
        pts = np.stack([np.zeros_like(r, float), c * dy, -r * dz], -1).reshape(-1, 3)
        return pts + g0

    def lumped_masses(self) -> np.ndarray:
        """(R*C,) [kg]: each particle carries a quarter of each adjacent cell (total W L density)."""
        wx, wy = np.ones(self.cols), np.ones(self.rows)
        wx[[0, -1]] = 0.5
        wy[[0, -1]] = 0.5
        cell = self.width / (self.cols - 1) * self.length / (self.rows - 1)
        return (np.outer(wy, wx) * cell * self.areal_density).reshape(-1)

    @property
    def mass(self) -> float:
        """Total cloth mass [kg]."""
        return self.width * self.length * self.areal_density

    def grasp_corners(self) -> tuple[int, int]:
        """Grid indices of the grasped corners (y = -W/2, y = +W/2)."""
        return 0, self.cols - 1

    def triangles(self) -> np.ndarray:
        """(F, 3) int grid triangles, our ``grid_triangles`` order."""
        return grid_triangles(self.rows, self.cols).numpy()

    def describe(self) -> dict:
        return {**asdict(self), "rows": self.rows, "cols": self.cols, "hang_z": HANG_Z}


def smoke_scene() -> PeerScene:
    """A coarse, short scene for tests and ``--quick``: long enough for the cloth to reach the ground."""
    return PeerScene(spacing=0.1, swing_s=0.25, settle_s=0.75)


class PeerSim(Protocol):
    """One engine's E cloths of a ``PeerScene`` (duck-typed: each peer module has one class)."""

    settings: dict
    """What the engine was set to (solver, steps, material, contact), as recorded in the JSON."""
    ground_offset: float
    """[m] height of a particle resting on the ground in this engine (its contact radius)."""

    def step(self, grasp_w: np.ndarray) -> None:
        """Advance one control frame; held corners move to ``grasp_w`` (E, 2, 3) [m] world."""

    def release(self) -> None:
        """Open both grippers of every env from the next frame on."""

    def positions(self) -> np.ndarray:
        """(E, N, 3) [m] world: grid order (N = R*C), or the engine's own mesh (``topology``)."""


def topology(sim) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """An engine's own mesh, where it remeshes the cloth (Genesis): ``sim.topology()`` gives triangles
    (F, 3), edges (K, 2) and their rest lengths (K,) [m]; None for the scene's grid."""
    return sim.topology() if hasattr(sim, "topology") else None


def _final_metrics(scene: PeerScene, x: np.ndarray, offset: float, topo) -> dict:
    """Landing figures of the final positions (E, N, 3), heights taken above the engine's rest height."""
    from clothfling.task.coverage import coverage, overlap_ratio

    band = CoverageCfg().ground_band
    verts = torch.as_tensor(x, dtype=torch.float32).clone()  # (E, N, 3) [m]
    verts[..., 2] -= offset
    finite = bool(torch.isfinite(verts).all())
    tris = torch.as_tensor(scene.triangles() if topo is None else topo[0])
    area = torch.full((verts.shape[0],), scene.width * scene.length)
    z = verts[..., 2]
    flat = float((z <= band).float().mean()) if finite else 0.0
    out = {
        "final_mean_height": float(z.mean()) if finite else math.inf,
        "flat_fraction": flat,
        "landed_flat": finite and flat >= LANDED_FLAT,
        "finite": finite,
    }
    if finite:
        out["coverage"] = float(coverage(verts, tris, area, height_aware=True).mean())
        out["coverage_projected"] = float(coverage(verts, tris, area, height_aware=False).mean())
        out["overlap_ratio"] = float(overlap_ratio(verts, tris).mean())
    else:
        out.update(coverage=0.0, coverage_projected=0.0, overlap_ratio=math.inf)
    return out


def _stretch(scene: PeerScene, x: np.ndarray, topo=None) -> float:
    """Max structural edge length / rest length over every env, from positions (E, N, 3); on an
    engine's own mesh (``topology``), over all of its edges."""
    if topo is not None:
        _, edges, rest = topo
        length = np.linalg.norm(x[:, edges[:, 0]] - x[:, edges[:, 1]], axis=-1)  # (E, K) [m]
        return float(np.nan_to_num(length / rest, nan=np.inf).max())
    e = x.shape[0]
    rows = torch.full((e,), scene.rows)
    lengths = torch.full((e,), scene.length)
    s = edge_stretch(torch.as_tensor(x, dtype=torch.float32), rows, scene.cols, lengths, scene.width)
    return float(s.max())


def drive(make: Callable[[PeerScene, int], PeerSim], scene: PeerScene, envs: int) -> dict:
    """Build ``envs`` cloths with ``make``, hang, swing, release, settle; time only the swing + settle
    ``step`` calls (the build and the hang, where every engine compiles, are reported apart)."""
    t0 = time.perf_counter()
    sim = make(scene, envs)
    topo = topology(sim)
    grasp0 = grasp_from_mid(swing_mid(0.0, envs), scene.width).double().numpy()  # (E, 2, 3) [m]
    for _ in range(round(scene.hang_s / scene.frame_dt)):
        sim.step(grasp0)
    setup_s = time.perf_counter() - t0
    n_jump = round(JUMP_TRANSIENT_S / scene.frame_dt)
    n_swing = round(scene.swing_s / scene.frame_dt)
    wall, peak, frames = 0.0, 1.0, 0
    schedule = swing_schedule(envs, scene.width, scene.swing_s, scene.settle_s, scene.frame_dt)
    for k, target, release in schedule:
        if release:
            sim.release()
        t = time.perf_counter()
        sim.step(target.double().numpy())
        wall += time.perf_counter() - t
        frames += 1
        if n_jump <= k < n_swing:
            peak = max(peak, _stretch(scene, sim.positions(), topo))
    return {
        "envs": envs,
        "frames": frames,
        "wall_s": wall,
        "setup_s": setup_s,
        "s_per_sim_s_per_env": wall / (frames * scene.frame_dt) / envs,
        "env_frames_per_s": envs * frames / wall,
        "max_stretch": peak,
        **_final_metrics(scene, sim.positions(), sim.ground_offset, topo),
        "settings": sim.settings,
    }

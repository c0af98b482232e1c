"""The engine issue's swing scene, timed: a module of its own below ``runner``, so the sections that
run it (``runner``'s cloth and features, ``gpu``'s block parity, ``materials``) import it from below."""

from __future__ import annotations

import time
from typing import Protocol

import torch

from clothfling.bench.scenes import edge_stretch, grasp_from_mid, hang, swing_mid, swing_schedule
from clothfling.config import ClothCfg, CoverageCfg, SimCfg
from clothfling.sim import EnvMaterials, make_cloth

JUMP_TRANSIENT_S = 0.1
"""The 1 Hz sine starts with a 0.94 m/s velocity jump; ``max_stretch_pinned`` skips its first 0.1 s
(reported separately as ``max_stretch_pinned_incl_start``)."""


class SwingOpts(Protocol):
    """What the scene reads of ``bench.runner.BenchOpts`` (typed here without importing it from above)."""

    device: str
    swing_s: float
    settle_s: float

    def sim(self, backend: str) -> SimCfg: ...


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def _height_stats(cloth, band: float) -> tuple[float, float]:
    """Mean height [m] and share of particles within ``band`` of the ground, over real particles."""
    z = cloth.positions()[..., 2]  # (E, n_max) [m]
    active = cloth.active_mask()
    mean = float((z * active).sum() / active.sum())
    flat = float(((z <= band) & active).sum() / active.sum())
    return mean, flat


def swing_scene(
    backend: str,
    envs: int,
    opts: SwingOpts,
    cloth_cfg: ClothCfg | None = None,
    materials: EnvMaterials | None = None,
) -> dict:
    """The engine issue's scene: 0.7 m cloths swung ``swing_s``, released, settled ``settle_s``; per-env
    ``materials`` (default: ``cloth_cfg``'s in every env)."""
    cloth_cfg = cloth_cfg or ClothCfg()
    sim = opts.sim(backend)
    lengths = torch.full((envs,), cloth_cfg.length_max)
    grasp0 = grasp_from_mid(swing_mid(0.0, envs), cloth_cfg.width)
    t0 = time.perf_counter()
    cloth = make_cloth(cloth_cfg, sim, lengths, grasp0.to(opts.device), materials)
    start = cloth.snapshot()
    cloth.step(grasp0.to(opts.device))  # loads/compiles every kernel
    _sync(opts.device)
    compile_s = time.perf_counter() - t0
    cloth.restore(start, torch.ones(envs, dtype=torch.bool, device=opts.device))
    hang(cloth, grasp0.to(opts.device), sim.frame_dt)
    n_swing, n_jump = round(opts.swing_s / sim.frame_dt), round(JUMP_TRANSIENT_S / sim.frame_dt)
    wall, max_stretch, max_stretch_jump, frames = 0.0, 1.0, 1.0, 0
    schedule = swing_schedule(envs, cloth_cfg.width, opts.swing_s, opts.settle_s, sim.frame_dt)
    for k, target, release in schedule:
        if release:
            cloth.set_grasped(torch.zeros(envs, 2, dtype=torch.bool, device=opts.device))
        target = target.to(opts.device)
        frames += 1
        _sync(opts.device)
        t = time.perf_counter()
        cloth.step(target)
        _sync(opts.device)
        wall += time.perf_counter() - t
        if k < n_swing:
            s = float(edge_stretch(cloth.positions(), cloth.rows, cloth.cols, lengths, cloth_cfg.width).max())
            max_stretch_jump = max(max_stretch_jump, s)
            if k >= n_jump:
                max_stretch = max(max_stretch, s)
    mean_h, flat = _height_stats(cloth, CoverageCfg().ground_band)
    return {
        "device": opts.device,
        "envs": envs,
        "frames": frames,
        "wall_s": wall,
        "compile_s": compile_s,
        "s_per_sim_s_per_env": wall / (frames * sim.frame_dt) / envs,
        "env_frames_per_s": envs * frames / wall,
        "max_stretch_pinned": max_stretch,
        "max_stretch_pinned_incl_start": max_stretch_jump,
        "final_mean_height": mean_h,
        "flat_fraction": flat,
        "diverged_envs": int(cloth.diverged().sum()),
        "shortcuts": list(getattr(cloth, "shortcuts", ())),
    }

"""Bitwise fingerprint of every cloth backend: sha256 of the state after a short fixed scene.

Why: a refactor of sim/ that claims to move code without changing physics must leave these hashes
as they were. Each backend (numba, Warp env-thread, Warp block, Newton VBD) runs the bench's swing
scene on cloths of five lengths, with air and self-contact on and per-env materials, releases the
grippers partway, and hashes positions, velocities and flags; ``--env`` adds one FlingEnv step of the
``ci`` preset (``env.last``). Run before and after a change and compare the lines:

    python scripts/sim_fingerprint.py [--frames 24] [--env] [--only numba,warp,block,vbd]
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from dataclasses import replace

import torch

from clothfling.bench import scenes
from clothfling.config import MaterialRanges
from clothfling.presets import env_preset
from clothfling.sim import draw_materials, make_cloth

BACKENDS = {
    "numba": {"cpu_impl": "numba"},
    "warp": {"cpu_impl": "warp"},
    "block": {"xpbd_kernel": "block"},
    "vbd": {"backend": "vbd"},
}


def digest(*tensors: torch.Tensor) -> str:
    """sha256 of the tensors' raw bytes, in order."""
    h = hashlib.sha256()
    for t in tensors:
        h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def run_backend(name: str, frames: int) -> str:
    """Hash of backend ``name``'s state after ``frames`` frames of the swing scene (release at 2/3)."""
    cfg = env_preset("ci")
    cloth = replace(cfg.cloth, air="drag-lift", self_contact=True)
    sim = replace(cfg.sim, **BACKENDS[name])
    lengths = torch.linspace(cloth.length_min, cloth.length_max, 5)
    mats = draw_materials(MaterialRanges(), 5, torch.Generator().manual_seed(7))
    mid = lambda k: scenes.swing_mid(k * sim.frame_dt, 5)  # noqa: E731
    c = make_cloth(cloth, sim, lengths, scenes.grasp_from_mid(mid(0), cloth.width), mats)
    for k in range(1, frames + 1):
        if k == 2 * frames // 3:
            c.set_grasped(torch.zeros(5, 2, dtype=torch.bool))
        c.step(scenes.grasp_from_mid(mid(k), cloth.width))
    return digest(c.positions(), c.velocities(), c.diverged())


def run_env() -> str:
    """Hash of one FlingEnv step of the ``ci`` preset (zero actions): rewards and final positions."""
    from clothfling.task.env import FlingEnv

    env = FlingEnv(env_preset("ci"))
    env.step(torch.zeros(env.num_envs, env.num_actions))
    last = env.last
    return digest(last.total, last.final_positions, last.corners_path_w, last.coverage_height_aware)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=24)
    p.add_argument("--only", default=",".join(BACKENDS))
    p.add_argument("--env", action="store_true")
    a = p.parse_args(argv)
    names = [n for n in a.only.split(",") if n]
    for n in names:
        if n not in BACKENDS:
            print(f"--only: {n!r} is not allowed; choose from {', '.join(BACKENDS)}", file=sys.stderr)
            return 2
    if not 1 <= a.frames <= 1000:
        print(f"--frames = {a.frames} out of range; allowed [1, 1000]", file=sys.stderr)
        return 2
    for n in names:
        print(f"{n:6s} {run_backend(n, a.frames)}", flush=True)
    if a.env:
        print(f"env    {run_env()}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

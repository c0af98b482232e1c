"""Bench sections for the motion layer and the task: DMP + IK cost, and whole placement episodes.

``motion``: DMP rollout and dual-arm IK of a 3 s episode (360 steps) for 64 and 4,096 envs, beside the
cloth time of the same episode, so the share of the motion layer is visible (goal: < 10 %).
``env``: FlingEnv placement episodes per second and env-frames/s, with the share of wall time spent
stepping the cloth (goal: >= 85 %).
"""

from __future__ import annotations

import dataclasses
import time

import torch

from clothfling.config import EnvCfg, SimCfg
from clothfling.motion.dmp import placement_trajectory
from clothfling.robot.dual_arm import make_scene, start_posture, track
from clothfling.task.env import NUM_ACTIONS, FlingEnv

MOTION_ENVS = (64, 4096)


def _time(fn, repeats: int = 1) -> float:
    """Best wall time of ``repeats`` calls [s]."""
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def _motion(envs: int, cfg: EnvCfg) -> dict:
    """DMP + IK timings for ``envs`` random actions on ``cfg.sim.device``."""
    dev = cfg.sim.device
    gen = torch.Generator().manual_seed(0)
    actions = (0.5 * torch.randn(envs, NUM_ACTIONS, generator=gen)).to(dev)
    start = torch.tensor(cfg.robot.home_xz, device=dev).expand(envs, 2).contiguous()
    scene = make_scene(cfg.robot, dev)
    q0 = start_posture(start, cfg.robot, scene)
    xz = placement_trajectory(actions, start, cfg.dmp, cfg.episode_s, cfg.sim.frame_dt)[0]
    dmp_s = _time(lambda: placement_trajectory(actions, start, cfg.dmp, cfg.episode_s, cfg.sim.frame_dt))
    ik_s = _time(lambda: track(xz.float(), cfg.robot, q0, scene))
    return {"envs": envs, "steps": xz.shape[1] - 1, "dmp_ms": 1e3 * dmp_s, "ik_ms": 1e3 * ik_s}


def _episode(cfg: EnvCfg) -> dict:
    """One timed placement episode (after a warm-up one) and the cloth's share of it."""
    env = FlingEnv(cfg)
    actions = torch.zeros(cfg.num_envs, NUM_ACTIONS, device=cfg.sim.device)
    env.step(actions)  # warm-up: kernels loaded, caches filled
    cloth_s = 0.0
    step = env.cloth.step

    def timed_step(grasp_w):
        nonlocal cloth_s
        t = time.perf_counter()
        step(grasp_w)
        cloth_s += time.perf_counter() - t

    env.cloth.step = timed_step
    wall = _time(lambda: env.step(actions))
    frames = round((cfg.episode_s + cfg.settle_s) / cfg.sim.frame_dt) * cfg.num_envs
    return {
        "envs": cfg.num_envs,
        "device": cfg.sim.device,
        "episode_wall_s": wall,
        "episodes_per_s": cfg.num_envs / wall,
        "env_frames_per_s": frames / wall,
        "cloth_share": cloth_s / wall,
    }


def motion_section(opts) -> dict:
    """DMP + IK for 64 and 4,096 envs x 360 steps, and the cloth time of a 64-env episode for scale."""
    cfg = dataclasses.replace(EnvCfg(), sim=SimCfg(device=opts.device))
    sizes = (4, 8) if opts.quick else MOTION_ENVS
    return {"runs": [_motion(n, cfg) for n in sizes]}


def env_section(opts) -> dict:
    """Placement episodes/s for 64 envs on CPU (4,096 on a GPU), with the cloth's share of wall time."""
    envs = 2 if opts.quick else (64 if opts.device == "cpu" else 4096)
    cfg = dataclasses.replace(EnvCfg(num_envs=envs), sim=SimCfg(device=opts.device))
    ep = _episode(cfg)
    motion = _motion(envs, cfg)
    ep["motion_share"] = (motion["dmp_ms"] + motion["ik_ms"]) / 1e3 / ep["episode_wall_s"]
    return ep

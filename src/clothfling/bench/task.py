"""Bench sections for the motion layer and the task: DMP + IK cost, and whole placement episodes.

``motion``: DMP rollout and dual-arm IK of a 3 s episode (360 steps) for 64 and 4,096 envs, beside the
cloth time of the same episode, so the share of the motion layer is visible (goal: < 10 %).
``env``: FlingEnv placement episodes per second and env-frames/s, with the share of wall time spent
stepping the cloth (goal: >= 85 %). On the CPU it times the 32-env ``quick`` preset on both CPU cloth
paths (``sim.cpu_impl`` numba and warp) from one resolved config, alternating in one process, and
reports their ratio (the throughput issue's goal: >= 5x).
"""

from __future__ import annotations

import dataclasses
import time

import torch

from clothfling.config import ConfigError, EnvCfg, SimCfg
from clothfling.motion.dmp import placement_trajectory
from clothfling.presets import env_preset
from clothfling.robot.dual_arm import start_posture, track
from clothfling.robot.scene import make_scene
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


class _TimedEnv:
    """A FlingEnv whose cloth steps are timed, so an episode's cloth share of wall time is known."""

    def __init__(self, cfg: EnvCfg):
        self.cfg, self.env, self.cloth_s = cfg, FlingEnv(cfg), 0.0
        for name in ("step", "run_episode"):  # run_episode: the block kernel's whole episode
            if hasattr(self.env.cloth, name):
                setattr(self.env.cloth, name, self._timed(getattr(self.env.cloth, name)))
        self.actions = torch.zeros(cfg.num_envs, NUM_ACTIONS, device=cfg.sim.device)

    def _timed(self, call):
        """``call`` with its wall time added to ``cloth_s``."""

        def timed(*args, **kwargs):
            t = time.perf_counter()
            out = call(*args, **kwargs)
            self.cloth_s += time.perf_counter() - t
            return out

        return timed

    def episode(self) -> dict:
        """Time one placement episode (kernels are loaded: construction settles and probes)."""
        cfg, self.cloth_s = self.cfg, 0.0
        t = time.perf_counter()
        self.env.step(self.actions)
        wall = time.perf_counter() - t
        frames = round((cfg.episode_s + cfg.settle_s) / cfg.sim.frame_dt) * cfg.num_envs
        return {
            "envs": cfg.num_envs,
            "device": cfg.sim.device,
            "cpu_impl": cfg.sim.cpu_impl,
            "episode_wall_s": wall,
            "episodes_per_s": cfg.num_envs / wall,
            "env_frames_per_s": frames / wall,
            "cloth_share": self.cloth_s / wall,
        }


def _episode(cfg: EnvCfg) -> dict:
    """One timed placement episode (after a warm-up one) and the cloth's share of it."""
    env = _TimedEnv(cfg)
    env.episode()  # warm-up: CUDA kernels loaded, caches filled
    return env.episode()


def _best(runs: list[dict]) -> dict:
    """The run with the shortest wall time (the least disturbed by other load)."""
    return min(runs, key=lambda r: r["episode_wall_s"])


def _cpu_impls(cfg: EnvCfg) -> dict[str, EnvCfg]:
    """``cfg`` with each CPU cloth path; refuses configs that differ in anything but ``sim.cpu_impl``."""
    out = {
        impl: dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, cpu_impl=impl))
        for impl in ("numba", "warp")
    }
    a, b = (dataclasses.asdict(c) for c in out.values())
    a["sim"].pop("cpu_impl"), b["sim"].pop("cpu_impl")
    if a != b:
        raise ConfigError("bench env: the numba and warp configs differ in more than sim.cpu_impl")
    return out


def _compare_cpu(cfg: EnvCfg, repeats: int) -> dict:
    """Episodes/s of both CPU cloth paths, alternating A, B ``repeats`` times in this process."""
    envs = {impl: _TimedEnv(c) for impl, c in _cpu_impls(cfg).items()}
    runs: dict[str, list[dict]] = {impl: [] for impl in envs}
    for _ in range(repeats):
        for impl, env in envs.items():
            runs[impl].append(env.episode())
    best = {impl: _best(r) for impl, r in runs.items()}
    out = dict(best["numba"])
    out["cpu_impls"] = best
    out["episodes_per_s_runs"] = {impl: [r["episodes_per_s"] for r in rs] for impl, rs in runs.items()}
    out["numba_over_warp"] = best["numba"]["episodes_per_s"] / best["warp"]["episodes_per_s"]
    return out


def motion_section(opts) -> dict:
    """DMP + IK for 64 and 4,096 envs x 360 steps, and the cloth time of a 64-env episode for scale."""
    cfg = dataclasses.replace(EnvCfg(), sim=SimCfg(device=opts.device))
    sizes = (4, 8) if opts.quick else MOTION_ENVS
    return {"runs": [_motion(n, cfg) for n in sizes]}


def env_section(opts) -> dict:
    """Placement episodes/s: on CPU the 32-env quick preset on both CPU cloth paths (2 envs with --quick),
    on a GPU 4,096 envs; with the cloth's and the motion layer's shares of wall time."""
    if opts.device == "cpu":
        base = env_preset("quick")
        cfg = dataclasses.replace(base, num_envs=2 if opts.quick else base.num_envs)
        ep = _compare_cpu(cfg, repeats=1 if opts.quick else 2)
    else:
        cfg = dataclasses.replace(EnvCfg(num_envs=2 if opts.quick else 4096), sim=SimCfg(device=opts.device))
        ep = _episode(cfg)
    motion = _motion(cfg.num_envs, cfg)
    ep["motion_share"] = (motion["dmp_ms"] + motion["ik_ms"]) / 1e3 / ep["episode_wall_s"]
    return ep

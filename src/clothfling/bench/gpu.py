"""``clothfling bench`` sections of the block-per-env kernel (``sim.xpbd_kernel = "block"``).

``gpu``: env-frames/s of the cloth step at ``--big-envs`` envs for the env-thread and the block kernel
(per-frame ``step`` and, for the block kernel, the episode graph ``run_frames``; block_dim 32 / 64 /
128 on CUDA at >= 4,096 envs). ``gpu_env``: whole FlingEnv placement episodes on the block kernel.
scripts/device-check.sh runs both at 256 .. 16,384 envs. Cloth lengths spread evenly over the range.
``block_parity``: the scripted motion suite (``bench.fidelity``) on both kernels and the per-motion
ensemble gap against twice its standard error (issue 14's criterion), plus the swing scene's peak
pinned stretch on each kernel.
"""

from __future__ import annotations

import dataclasses
import time

import torch
import warp as wp

from clothfling.bench.scenes import SUITE_LENGTHS, grasp_from_mid, motion_suite, swing_mid
from clothfling.bench.swing import swing_scene
from clothfling.config import ClothCfg, EnvCfg, SimCfg

SWING_FRAMES = 60
"""Frames of the timed swing (0.5 s at 120 Hz) per measurement on CUDA; the env-thread kernel gets
ENV_THREAD_FRAMES at >= 4,096 envs, as one GPU thread per env is slow to step thousands of cloths."""
ENV_THREAD_FRAMES = 12
CUDA_BLOCK_DIMS = (32, 64, 128)


def _sim(device: str, kernel: str) -> SimCfg:
    """The default ``SimCfg`` on the Warp kernel ``kernel`` (``cpu_impl="warp"``: on the CPU the numba path
    would otherwise stand in for the env-thread kernel; it is bitwise equal, but this compares Warp's)."""
    return SimCfg(device=device, xpbd_kernel=kernel, cpu_impl="warp")


def _sync(device: str) -> None:
    wp.synchronize_device(device)


def _lengths(envs: int, cloth: ClothCfg) -> torch.Tensor:
    """(E,) [m] lengths spread evenly over the allowed range (cloth sizes differ per env)."""
    return torch.linspace(cloth.length_min, cloth.length_max, envs, dtype=torch.float64)


def _targets(envs: int, frames: int, width: float, frame_dt: float, device: str) -> torch.Tensor:
    """(E, F, 2, 3) [m] the swing scene's grasp targets for frames 0 .. F-1."""
    mids = [swing_mid(f * frame_dt, envs) for f in range(frames)]
    return torch.stack([grasp_from_mid(m, width) for m in mids], 1).to(device)


def _build(kernel: str, envs: int, device: str, block_dim: int | None):
    from clothfling.sim import make_cloth
    from clothfling.sim.xpbd.block.backend import BlockXpbdCloth

    cloth_cfg, sim = ClothCfg(), _sim(device, kernel)
    grasp0 = grasp_from_mid(swing_mid(0.0, envs), cloth_cfg.width).to(device)
    if kernel == "block":
        return BlockXpbdCloth(cloth_cfg, sim, _lengths(envs, cloth_cfg), grasp0, block_dim=block_dim)
    return make_cloth(cloth_cfg, sim, _lengths(envs, cloth_cfg), grasp0)


def step_rate(kernel: str, envs: int, frames: int, device: str, block_dim: int | None = None) -> dict:
    """env-frames/s of ``frames`` per-frame steps of the swing scene (after a compile step); for the
    block kernel also of the same frames as one ``run_frames`` episode (graph on CUDA)."""
    sim = SimCfg()
    t0 = time.perf_counter()
    cloth = _build(kernel, envs, device, block_dim)
    targets = _targets(envs, frames + 1, ClothCfg().width, sim.frame_dt, device)
    start = cloth.snapshot()
    cloth.step(targets[:, 0])
    _sync(device)
    out: dict = {"kernel": kernel, "envs": envs, "frames": frames, "setup_s": time.perf_counter() - t0}
    if kernel == "block":
        out["block_dim"] = cloth.block_dim
    everyone = torch.ones(envs, dtype=torch.bool, device=device)
    cloth.restore(start, everyone)
    t = time.perf_counter()
    for f in range(1, frames + 1):
        cloth.step(targets[:, f])
    _sync(device)
    out["env_frames_per_s"] = envs * frames / (time.perf_counter() - t)
    out["diverged_envs"] = int(cloth.diverged().sum())
    if kernel == "block":
        cloth.restore(start, everyone)
        t = time.perf_counter()
        cloth.run_frames(targets)  # first call captures on CUDA
        _sync(device)
        out["episode_first_s"] = time.perf_counter() - t
        cloth.restore(start, everyone)
        t = time.perf_counter()
        cloth.run_frames(targets)
        _sync(device)
        out["episode_env_frames_per_s"] = envs * frames / (time.perf_counter() - t)
        out["episode_diverged_envs"] = int(cloth.diverged().sum())
    return out


def episode_rate(envs: int, device: str) -> dict:
    """Whole FlingEnv placement episodes (zero actions) on the block kernel (``bench.task``)."""
    from clothfling.bench.task import _episode

    cfg = dataclasses.replace(EnvCfg(num_envs=envs), sim=SimCfg(device=device, xpbd_kernel="block"))
    t = time.perf_counter()
    out = _episode(cfg)
    out["setup_and_two_episodes_s"] = time.perf_counter() - t
    return out


def _sizes(opts) -> tuple[int, int, int]:
    """(envs, block-kernel frames, env-thread frames) of a ``gpu`` run."""
    cuda = opts.device.startswith("cuda")
    envs = min(opts.big_envs, 2) if opts.quick else opts.big_envs
    frames = 4 if opts.quick else (SWING_FRAMES if cuda else 12)
    return envs, frames, frames if (opts.quick or envs < 4096) else ENV_THREAD_FRAMES


def gpu_section(opts) -> dict:
    """The cloth step on both kernels at ``big_envs`` (the block_dim sweep on CUDA at >= 4,096 envs)."""
    envs, frames, thread_frames = _sizes(opts)
    cuda = opts.device.startswith("cuda")
    dims = CUDA_BLOCK_DIMS if cuda and envs >= 4096 else (None,)
    out: dict = {"device": opts.device, "envs": envs, "runs": []}
    out["runs"].append(step_rate("env-thread", envs, thread_frames, opts.device))
    for bd in dims:
        out["runs"].append(step_rate("block", envs, frames, opts.device, bd))
    print("\n".join(gpu_summary(out)), flush=True)  # runner.summary does not know this section
    return out


def gpu_env_section(opts) -> dict:
    """Whole FlingEnv placement episodes on the block kernel at ``big_envs`` envs."""
    out = episode_rate(_sizes(opts)[0], opts.device)
    print(
        f"FlingEnv block {out['envs']} envs: {out['episodes_per_s']:.1f} episodes/s, "
        f"{out['env_frames_per_s']:.0f} env-frames/s",
        flush=True,
    )
    return out


def gpu_summary(res: dict) -> list[str]:
    lines = []
    for r in res["runs"]:
        bd = f" bd {r['block_dim']:3d}" if "block_dim" in r else ""
        graph = f", episode {r['episode_env_frames_per_s']:.0f}" if "episode_env_frames_per_s" in r else ""
        lines.append(
            f"{r['kernel']:10s}{bd} {r['envs']:6d} envs: step {r['env_frames_per_s']:.0f}{graph} env-frames/s"
        )
    return lines


def suite_gaps(device: str, names: list[str], scales: tuple[float, ...], lengths_1: tuple[float, ...],
               settle: float, workers: int = 1) -> dict:  # fmt: skip
    """The motion suite on both kernels: per-motion ensemble-mean gap (block - env-thread) [points],
    its standard error and whether |gap| <= 2 s.e. (``bench.fidelity.gaps``)."""
    from clothfling.bench.fidelity import gaps, run_backend

    runs = {
        k: run_backend(ClothCfg(), _sim(device, k), names, scales, lengths_1, settle, workers)
        for k in ("block", "env-thread")
    }
    g = gaps(runs["block"]["motions"], runs["env-thread"]["motions"], len(scales))
    se = g["motion_mean_gap_se_points"]
    g["within_2se"] = {
        n: se[n] is not None and abs(d) <= 2.0 * se[n] for n, d in g["motion_mean_gap_points"].items()
    }
    g["sim_wall_s"] = {k: r["sim_wall_s"] for k, r in runs.items()}
    g["diverged_envs"] = {k: r["diverged_envs"] for k, r in runs.items()}
    g["motions"] = {k: r["motions"] for k, r in runs.items()}
    return g


def _with_kernel(opts, kernel: str):
    """``opts`` (a ``BenchOpts``) whose ``sim(backend)`` uses the xpbd kernel ``kernel``."""
    cls = type(opts)

    class _KernelOpts(cls):
        def sim(self, backend: str) -> SimCfg:
            return dataclasses.replace(cls.sim(self, backend), xpbd_kernel=kernel, cpu_impl="warp")

    return _KernelOpts(**{f.name: getattr(opts, f.name) for f in dataclasses.fields(opts)})


def block_parity_section(opts) -> dict:
    """Issue 14's statistical parity of the block kernel: swing-scene stretch and the motion suite."""
    names = [m.name for m in motion_suite() if not opts.motions or m.name in opts.motions]
    lengths_1, settle = (SUITE_LENGTHS[1:2], 0.1) if opts.quick else (SUITE_LENGTHS, 0.5)
    if opts.quick:
        names = names[:1]
    stretch = {}
    for kernel in ("env-thread", "block"):
        r = swing_scene("xpbd", opts.envs, _with_kernel(opts, kernel))
        stretch[kernel] = {
            k: r[k] for k in ("max_stretch_pinned", "env_frames_per_s", "flat_fraction", "diverged_envs")
        }
    out = {
        "swing": stretch,
        "lengths": list(lengths_1),
        "time_scales": list(opts.time_scales),
        "settle_s": settle,
    }
    out["suite"] = suite_gaps(opts.device, names, opts.time_scales, lengths_1, settle, opts.workers)
    print("\n".join(block_parity_summary(out)), flush=True)  # runner.summary does not know this section
    return out


def block_parity_summary(res: dict) -> list[str]:
    lines = [f"swing stretch {k}: {r['max_stretch_pinned']:.4f}" for k, r in res["swing"].items()]
    s = res["suite"]
    for n, g in s["motion_mean_gap_points"].items():
        se = s["motion_mean_gap_se_points"][n]
        ok = "ok" if s["within_2se"][n] else "OUTSIDE 2 s.e."
        lines.append(
            f"  {n}: block - env-thread {g:+.1f} +- {se if se is None else round(se, 1)} points ({ok})"
        )
    return lines

"""Bench sections for per-env materials (issue 19): what randomised materials cost, and what the probe
tells about them.

``materials``: the cloth section's swing scene at ``big_envs`` on the xpbd backend, once with every env
cotton and once with materials drawn from ``MaterialRanges``, alternating ``REPEATS`` times in one
process (best of each). A random batch can cost more than the plumbing: bending runs in every sweep
unless every env of the batch is soft enough for ``cloth.xpbd_shortcuts``' bend-once shortcut.
``probe_material``: how much of the material the 92-dim probing observation carries. FlingEnvs of
randomised materials and lengths are probed (training cloths from one seed, held-out cloths from
another); a ridge least-squares fit from the observation's probing part (28:92: the absolute frame and
the free corners at the 8 samples) to each material field is scored by R^2 on the held-out cloths, for
the paper's probing motion and for ``brisk``, a faster, deeper one (``PROBES``; within the Panda's
Cartesian limits, ``motion.probing.check_limits``).
"""

from __future__ import annotations

import math
from dataclasses import replace

import torch

from clothfling.bench.swing import swing_scene
from clothfling.config import MATERIAL_FIELDS, EnvCfg, MaterialCfg, MaterialRanges, ProbeCfg
from clothfling.presets import env_preset
from clothfling.sim import draw_materials

REPEATS = 3
"""Alternating timing runs per variant in ``materials`` (best of each)."""
PROBES: dict[str, ProbeCfg] = {
    "paper": ProbeCfg(),
    "brisk": ProbeCfg(shake_amplitude=0.12, shake_hz=1.5, dip_amplitude=0.2),
    "pause": ProbeCfg(pause_s=1.0),
}
"""Probing motions scored by ``probe_material``: the paper's (1 Hz 10 cm shake, 10 cm dip; 0.63 m/s,
6.3 m/s^2 peak), a brisker one (1.5 Hz 12 cm shake, 20 cm dip; 1.15 m/s, 11.5 m/s^2), which drives
the cloth faster through the air, where drag separates light from heavy, and the paper's motion in
2 s followed by a 1 s pause (0.65 m/s, 6.3 m/s^2), whose last three samples see the free ring-down."""
TRAIN_CLOTHS, TEST_CLOTHS, BATCH = 256, 128, 64
"""Cloths fitted and scored per probe, and envs per FlingEnv batch."""
RIDGE = 1e-2
"""Ridge weight on the standardised features (64 features from 256 cloths: plain least squares overfits)."""
TARGETS: tuple[str, ...] = ("length", *MATERIAL_FIELDS)
"""Regressed quantities; compliances as log10, the others as they are."""


def materials_section(opts) -> dict:
    """Env-frames/s of the swing scene with fixed (cotton) and randomised materials on the xpbd backend."""
    envs = opts.big_envs
    mats = draw_materials(MaterialRanges(), envs, torch.Generator().manual_seed(0))
    runs: dict[str, list[dict]] = {"fixed": [], "random": []}
    for _ in range(REPEATS):
        runs["fixed"].append(swing_scene("xpbd", envs, opts))
        runs["random"].append(swing_scene("xpbd", envs, opts, materials=mats))
    best = {k: max(v, key=lambda r: r["env_frames_per_s"]) for k, v in runs.items()}
    return {
        "envs": envs,
        "repeats": REPEATS,
        "runs": best,
        "random_vs_fixed_speed": best["random"]["env_frames_per_s"] / best["fixed"]["env_frames_per_s"],
    }


def probe_env(probe: ProbeCfg, device: str, air: str | None = None) -> EnvCfg:
    """The ``variety`` env probed by ``probe`` on random materials, in ``air`` (None: the preset's)."""
    base = env_preset("variety")
    cloth = base.cloth if air is None else replace(base.cloth, air=air)
    sim = replace(base.sim, device=device)
    return replace(base, probe=probe, sim=sim, cloth=cloth, material=MaterialCfg("random"))


def probe_dataset(base: EnvCfg, n: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(n, 64) probing observations and (n, 6) targets (``TARGETS``) of ``n`` randomised cloths."""
    from clothfling.task.env import FlingEnv

    xs, ys = [], []
    for k in range(math.ceil(n / BATCH)):
        env = FlingEnv(replace(base, num_envs=min(BATCH, n - k * BATCH), seed=seed + k))
        xs.append(env.get_observations()["policy"][:, 28:92].double().cpu())
        m = env.materials
        cols = [env.lengths.cpu(), m.areal_density, m.shear_compliance.log10(), m.bend_compliance.log10()]
        ys.append(torch.stack([*cols, m.damping, m.friction], 1))
    return torch.cat(xs), torch.cat(ys)


def ridge_r2(x_fit, y_fit, x_test, y_test, ridge: float = RIDGE) -> torch.Tensor:
    """(T,) held-out R^2 of a ridge least-squares fit y ~ [standardised x, 1] (x (N, D), y (N, T))."""
    mu, sd = x_fit.mean(0), x_fit.std(0).clamp_min(1e-9)
    z_fit, z_test = (x_fit - mu) / sd, (x_test - mu) / sd
    d = z_fit.shape[1]
    a = torch.cat([z_fit, torch.ones(len(z_fit), 1, dtype=z_fit.dtype)], 1)  # (N, D+1)
    reg = math.sqrt(ridge * len(z_fit)) * torch.eye(d, d + 1, dtype=a.dtype)  # (D, D+1), bias unpenalised
    zeros = torch.zeros(d, y_fit.shape[1], dtype=y_fit.dtype)
    w = torch.linalg.lstsq(torch.cat([a, reg]), torch.cat([y_fit, zeros])).solution  # (D+1, T)
    pred = torch.cat([z_test, torch.ones(len(z_test), 1, dtype=z_test.dtype)], 1) @ w
    sse = ((pred - y_test) ** 2).sum(0)
    sst = ((y_test - y_test.mean(0)) ** 2).sum(0)
    return 1.0 - sse / sst


def probe_material_section(opts) -> dict:
    """Held-out R^2 of the probe-to-material regression, per probing motion and target."""
    n_fit, n_test = (16, 8) if opts.quick else (TRAIN_CLOTHS, TEST_CLOTHS)
    out: dict = {"train_cloths": n_fit, "test_cloths": n_test, "ridge": RIDGE, "targets": list(TARGETS)}
    out["ranges"] = {k: list(getattr(MaterialRanges(), k)) for k in MATERIAL_FIELDS}
    for name, probe in PROBES.items():
        base = probe_env(probe, opts.device, opts.probe_air)
        out["air"] = base.cloth.air
        x_fit, y_fit = probe_dataset(base, n_fit, 100)
        x_test, y_test = probe_dataset(base, n_test, 900)
        r2 = ridge_r2(x_fit, y_fit, x_test, y_test)
        out[name] = {"probe": vars(probe), "r2": dict(zip(TARGETS, r2.tolist(), strict=True))}
    return out


def materials_summary(results: dict) -> list[str]:
    """Summary lines of the ``materials`` and ``probe_material`` sections (those present)."""
    lines = []
    mat = results.get("materials")
    if mat:
        fixed, rand = mat["runs"]["fixed"], mat["runs"]["random"]
        lines.append(
            f"materials {mat['envs']} envs: fixed {fixed['env_frames_per_s']:.0f}, random "
            f"{rand['env_frames_per_s']:.0f} env-frames/s ({mat['random_vs_fixed_speed']:.3f}x; "
            f"shortcuts {fixed['shortcuts']} vs {rand['shortcuts']})"
        )
    probe = results.get("probe_material")
    for name in PROBES if probe else ():
        r2 = probe[name]["r2"]
        lines.append(
            f"probe {name} (air {probe.get('air', 'drag-lift')}): held-out R^2 "
            + ", ".join(f"{k} {v:.2f}" for k, v in r2.items())
        )
    return lines

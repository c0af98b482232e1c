"""Evaluation on unseen cloths (paper Section VI-B): deterministic policy -> Tables I and II.

The held-out lengths come from ``EvalCfg.seed`` (>= 1,000,000, disjoint from training seeds) and are the
same for every method, as in the paper ("cloth lengths were randomly selected but were the same for each
method"). Every cloth is probed exactly as in training; static-start policies see zeroed probing parts.
Materials likewise (``heldout_materials``): the run's fixed material, or one draw per cloth from the
eval seed, the same for every method trained on the same ranges.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import torch
from tensordict import TensorDict

from clothfling import progress
from clothfling.config import MATERIAL_FIELDS, EnvCfg, EvalCfg, TrainCfg, ablation_of
from clothfling.rl.checkpoint import (
    actor_sha256,
    load_checkpoint,
    load_config,
    load_weights,
    resolve_checkpoint,
)
from clothfling.sim.materials import EnvMaterials, draw_materials
from clothfling.task.rewards import TERMS

COVERAGE_THRESHOLD = 0.8
FAST_TCP = 1.0
"""[m/s] Peak TCP speed the issue calls dynamic (``diagnostics.peak_tcp_speed.frac_above_1``)."""
LIMIT_RATIOS: tuple[str, ...] = (
    "q_excess",
    "qd_ratio",
    "qdd_ratio",
    "jerk_ratio",
    "cart_speed_ratio",
    "cart_acc_ratio",
    "max_pos_residual",
    "max_rot_residual",
)
"""``robot.feasibility.Feasibility`` fields reported per cloth, as ``limit_<name>`` of what ran."""


def heldout_lengths(cfg: TrainCfg, ev: EvalCfg) -> torch.Tensor:
    """(n_cloths,) [m] unseen lengths drawn uniformly from the cloth range with the eval seed."""
    from clothfling.task.env import uniform_lengths

    return uniform_lengths(cfg.env.cloth, ev.n_cloths, torch.Generator().manual_seed(ev.seed))


def heldout_materials(cfg: TrainCfg, ev: EvalCfg) -> EnvMaterials:
    """(n_cloths,) unseen materials: the run's fixed one, or drawn from its ranges with the eval seed
    right after ``heldout_lengths``' draws (modes random and single), so every method trained on the same
    ranges meets the same (length, material) cloths."""
    from clothfling.task.env import uniform_lengths

    env = cfg.env
    if env.material.mode == "fixed":
        return EnvMaterials.fixed(env.cloth, ev.n_cloths)
    gen = torch.Generator().manual_seed(ev.seed)
    uniform_lengths(env.cloth, ev.n_cloths, gen)  # the lengths' draws come first
    return draw_materials(env.material.ranges, ev.n_cloths, gen)


def load_policy(env, cfg: TrainCfg, checkpoint: Path | None):
    """The deterministic actor (with its observation normaliser) from ``checkpoint``, or untrained."""
    from clothfling.rl.train import make_runner

    torch.manual_seed(cfg.seed)
    runner = make_runner(env, cfg.ppo)
    if checkpoint is not None:
        data = load_checkpoint(checkpoint, str(env.device), expect=cfg, actor_only=True)
        load_weights(runner.alg, data, checkpoint, actor_only=True)
    return runner.get_inference_policy(str(env.device))


def run_policy(
    cfg: TrainCfg,
    lengths: torch.Tensor,
    checkpoint: Path | None,
    record_every: int = 0,
    materials: EnvMaterials | None = None,
):
    """A FlingEnv on ``lengths`` (E,) [m] and ``materials`` (default: the env's own draw) after one
    deterministic episode (recorded every k frames if > 0)."""
    from clothfling.task.env import FlingEnv

    env_cfg = dataclasses.replace(cfg.env, num_envs=len(lengths), probe_mode="once")
    env = FlingEnv(env_cfg, lengths=lengths, materials=materials)
    policy = load_policy(env, cfg, checkpoint)
    env.record_every = record_every
    with torch.inference_mode():
        env.step(per_env_actions(policy, env.get_observations()))
    return env


FIG_LENGTHS = (0.45, 0.53, 0.62, 0.70)  # four cloths for Fig. 4 and the video, shortest to longest
RECORD_EVERY = 4  # frames: 120 Hz / 4 = 30 fps


def record_rollout(cfg: TrainCfg, run_dir: Path):
    """A recorded deterministic episode of the trained policy on the ``FIG_LENGTHS`` cloths (the
    figures' and videos' rollout, for a report's own run and for the shipped showcase alike)."""
    lengths = torch.tensor(FIG_LENGTHS, dtype=torch.float64)
    return run_policy(cfg, lengths, resolve_checkpoint(run_dir)[1], RECORD_EVERY)


def per_env_actions(policy, obs: TensorDict) -> torch.Tensor:
    """(E, 55) deterministic actions, one env at a time: a batched GEMM rounds each row differently
    for different batch sizes (torch 2.13 CPU, measured), and an env's action must not depend on its
    batch. E small MLP passes cost milliseconds against the episode's seconds."""
    return torch.cat([policy(obs[i : i + 1]) for i in range(obs.batch_size[0])])


def rollout_cloths(
    cfg: TrainCfg,
    lengths: torch.Tensor,
    checkpoint: Path | None,
    batch_envs: int,
    materials: EnvMaterials | None = None,
) -> list[dict]:
    """Run the deterministic policy once on every cloth of ``lengths`` (N,) [m] and ``materials`` (N,)
    (default: the run's cloth material); one dict of results per cloth."""
    if materials is None:
        materials = EnvMaterials.fixed(cfg.env.cloth, len(lengths))
    rows: list[dict] = []
    shown = progress.bar(len(lengths), f"eval {ablation_of(cfg.env)}", "cloth")
    for start in range(0, len(lengths), batch_envs):
        chunk = lengths[start : start + batch_envs]
        mats = EnvMaterials(**{k: getattr(materials, k)[start : start + batch_envs] for k in MATERIAL_FIELDS})
        r = run_policy(cfg, chunk, checkpoint, materials=mats).last
        shown.update(len(chunk))
        for i, length in enumerate(chunk.tolist()):
            row = {
                "length": length,
                **{k: float(getattr(mats, k)[i]) for k in MATERIAL_FIELDS},
                "coverage_height_aware": float(r.coverage_height_aware[i]),
                "coverage_projected": float(r.coverage_projected[i]),
                "flipped": float(r.flipped[i]),
                "overlap": float(r.overlap[i]),
                "safety_violation": bool(r.safety[i]),
                "diverged": bool(r.diverged[i]),
                "total": float(r.total[i]),
            }
            row |= {f"{k}_raw": float(r.terms[k][i]) for k in TERMS}
            row |= {f"{k}_weighted": float(r.weighted[k][i]) for k in TERMS}
            rows.append(row | _motion_row(r, i))
    shown.close()
    return rows


def _motion_row(r, i: int) -> dict:
    """Cloth i's dynamics, limit ratios (executed, and the request's velocity/acceleration) and stretch."""
    from clothfling.robot.retime import within_limits

    row = {
        "mesh_area_ratio": float(r.mesh_area_ratio[i]),
        "peak_tcp_speed": float(r.peak_tcp_speed[i]),
        "fling": bool(r.fling[i]),
        "fling_margin": float(r.fling_margin[i]),
        "time_scale": float(r.time_scale[i]),
        "rejected": bool(r.rejected[i]),
        "within_limits": bool(within_limits(r.executed)[i]),
    }
    row |= {f"limit_{k}": float(getattr(r.executed, k)[i]) for k in LIMIT_RATIOS}
    row |= {f"requested_{k}": float(getattr(r.requested, k)[i]) for k in ("qd_ratio", "qdd_ratio")}
    return row


def _stats(values: list[float]) -> dict[str, float]:
    t = torch.tensor(values, dtype=torch.float64)
    return {"mean": float(t.mean()), "std": float(t.std(unbiased=False))}


def _coverage_stats(values: list[float]) -> dict[str, float]:
    t = torch.tensor(values, dtype=torch.float64)
    return {**_stats(values), "frac_above_80": float((t > COVERAGE_THRESHOLD).double().mean())}


def _max_stats(values: list[float]) -> dict[str, float]:
    return {**_stats(values), "max": max(values)}


def _motion_diagnostics(col: dict[str, list]) -> dict:
    """Summaries of the per-cloth dynamics, limits and stretch (issue 15 items 3-5)."""
    n = len(col["peak_tcp_speed"])
    speed = col["peak_tcp_speed"]
    return {
        "peak_tcp_speed": {
            **_stats(speed),
            "min": min(speed),
            "frac_above_1": sum(v >= FAST_TCP for v in speed) / n,
        },
        "fling_frac": sum(col["fling"]) / n,
        **({"fling_margin": _max_stats(col["fling_margin"])} if "fling_margin" in col else {}),
        "coverage_max": {
            "height_aware": max(col["coverage_height_aware"]),
            "projected": max(col["coverage_projected"]),
        },
        "mesh_area_ratio": _max_stats(col["mesh_area_ratio"]),
        "limits": {
            "within_frac": sum(col["within_limits"]) / n,
            "time_scaled_frac": sum(v > 1.0 for v in col["time_scale"]) / n,
            "time_scale": _max_stats(col["time_scale"]),
            "rejected_frac": sum(col.get("rejected", [])) / n,
            **{k: _max_stats(col[f"limit_{k}"]) for k in LIMIT_RATIOS},
            **{f"requested_{k}": _max_stats(col[f"requested_{k}"]) for k in ("qd_ratio", "qdd_ratio")},
        },
    }


EVAL_VERSION = 2
"""Version of the evaluation code an eval JSON came from; 2: batch-invariant episodes and policy calls
(issue 32), the physics recorded. ``reproduce.eval_or_reuse`` redoes any other."""


def physics_of(env: EnvCfg) -> dict[str, str]:
    """The named physics a result depends on (DESIGN.md convention 12): air model, limits, robot."""
    return {"air": env.cloth.air, "limits": env.limits, "robot": env.robot.model}


def summarise(
    rows: list[dict],
    *,
    method: str,
    checkpoint: str | None,
    seed: int,
    limits: str,
    physics: dict[str, str] | None = None,
) -> dict:
    """The eval JSON (schema in README): Table I, Table II, diagnostics and per-cloth rows.

    ``limits`` is the env's limits mode (``EnvCfg.limits``), ``physics`` its ``physics_of``. Rows
    without the motion keys (rows kept from before they existed, or a test's minimal row) give the
    diagnostics without motion summaries.
    """
    col = {k: [r[k] for r in rows] for k in rows[0]}
    rewards = {k: {"raw": _stats(col[f"{k}_raw"]), "weighted": _stats(col[f"{k}_weighted"])} for k in TERMS}
    rewards["total"] = {"raw": _stats(col["total"]), "weighted": _stats(col["total"])}
    return {
        "n_cloths": len(rows),
        "method": method,
        "checkpoint": checkpoint,
        "seed": seed,
        "limits": limits,
        "physics": physics or {"limits": limits},
        "eval_version": EVAL_VERSION,
        "coverage": {
            "height_aware": _coverage_stats(col["coverage_height_aware"]),
            "projected": _coverage_stats(col["coverage_projected"]),
        },
        "rewards": rewards,
        "diagnostics": {
            "flipped": _stats(col["flipped"]),
            "overlap": _stats(col["overlap"]),
            "safety_violation_frac": sum(col["safety_violation"]) / len(rows),
            "diverged": sum(col["diverged"]),
            **(_motion_diagnostics(col) if "peak_tcp_speed" in col else {}),
        },
        "per_cloth": rows,
    }


UNHASHED_AT_DEFAULT: dict[tuple[str, ...], object] = {("probe", "pause_s"): 0.0}
"""Env fields added after the stored evals were hashed, left out of ``env_sha256`` at their default
(which reproduces those runs): a new option then keeps every stored eval matched, and its other
values hash as they should."""


def env_sha256(cfg: TrainCfg) -> str:
    """The SHA-256 of the resolved env config's canonical JSON: the physics, robot and task evaluated."""
    tree = dataclasses.asdict(cfg.env)
    for *parents, name in UNHASHED_AT_DEFAULT:
        node = tree
        for key in parents:
            node = node[key]
        if node[name] == UNHASHED_AT_DEFAULT[(*parents, name)]:
            del node[name]
    return hashlib.sha256(json.dumps(tree, sort_keys=True).encode()).hexdigest()


def provenance(cfg: TrainCfg, checkpoint: Path | None) -> dict[str, str | None]:
    """What an eval was made from, so a stored eval is reused only for exactly those weights and env.

    The actor's weights, not the file's bytes: a retrained checkpoint differs, while the ``policy.pt``
    made from a checkpoint evaluates bit-identically to it and matches its evals."""
    data = None if checkpoint is None else load_checkpoint(checkpoint, "cpu", actor_only=True)
    return {
        "actor_sha256": None if data is None else actor_sha256(data),
        "env_sha256": env_sha256(cfg),
    }


def evaluate(target: Path, ev: EvalCfg, *, untrained: bool = False) -> dict:
    """Evaluate a run folder (latest checkpoint) or a checkpoint file on ``ev.n_cloths`` unseen cloths."""
    run_dir, checkpoint = resolve_checkpoint(target) if not untrained else (target, None)
    cfg = load_config(run_dir)
    if checkpoint is not None:
        load_checkpoint(checkpoint, "cpu", expect=cfg, actor_only=True)  # a bad file fails before simulating
    mats = heldout_materials(cfg, ev)
    rows = rollout_cloths(cfg, heldout_lengths(cfg, ev), checkpoint, ev.batch_envs, mats)
    return summarise(
        rows,
        method=ablation_of(cfg.env),
        checkpoint=None if checkpoint is None else str(checkpoint),
        seed=ev.seed,
        limits=cfg.env.limits,
        physics=physics_of(cfg.env),
    ) | provenance(cfg, checkpoint)

"""RSL-RL PPO on FlingEnv: the runner glue, logging, atomic checkpoints and resume.

The PPO maths is RSL-RL's (``rsl_rl.algorithms.PPO`` built by ``OnPolicyRunner``). We drive its
act / process_env_step / compute_returns / update cycle ourselves, exactly as ``OnPolicyRunner.learn``
does, only to own the side effects: a progress bar, a CSV row per iteration, TensorBoard, and checkpoints
written atomically so that ``resume`` continues a killed run losing at most one save interval.
One-step episodes: the env reports ``dones = 1`` every step and never ``time_outs``, so the GAE collapses
to A = r_T - V(s0) (paper Eq. 9).
"""

from __future__ import annotations

import csv
import math
import os
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import torch
from tqdm import tqdm

from clothfling.atomic import atomic_torch_save
from clothfling.config import ConfigError, PpoCfg, TrainCfg
from clothfling.rl.checkpoint import (
    CheckpointError,
    checkpoints,
    load_checkpoint,
    load_config,
    save_config,
)

METRICS_NAME = "metrics.csv"


def rsl_rl_cfg(ppo: PpoCfg) -> dict:
    """The RSL-RL 5.x train-config dict for our PPO settings."""
    mlp = {
        "class_name": "MLPModel",
        "hidden_dims": list(ppo.hidden_dims),
        "activation": "elu",
        "obs_normalization": ppo.obs_normalization,
    }
    return {
        "num_steps_per_env": ppo.num_steps_per_env,
        "save_interval": 10**9,  # we save ourselves, atomically
        "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
        "algorithm": {
            "class_name": "PPO",
            "learning_rate": ppo.learning_rate,
            "schedule": ppo.schedule,
            "desired_kl": ppo.desired_kl,
            "num_learning_epochs": ppo.num_learning_epochs,
            "num_mini_batches": ppo.num_mini_batches,
            "clip_param": ppo.clip_param,
            "max_grad_norm": ppo.max_grad_norm,
            "value_loss_coef": ppo.value_loss_coef,
            "entropy_coef": ppo.entropy_coef,
            "use_clipped_value_loss": True,
            "gamma": 0.99,  # irrelevant for one-step episodes (dones = 1)
            "lam": 0.95,
        },
        "actor": {
            **mlp,
            "distribution_cfg": {
                "class_name": "GaussianDistribution",
                "init_std": ppo.init_std,
                "std_type": "scalar",
            },
        },
        "critic": dict(mlp),
    }


def make_runner(env, ppo: PpoCfg):
    """An ``OnPolicyRunner`` with no log dir: we do logging and saving ourselves."""
    from rsl_rl.runners import OnPolicyRunner

    return OnPolicyRunner(env, rsl_rl_cfg(ppo), log_dir=None, device=str(env.device))


def prepare_run_dir(
    out: Path, cfg: TrainCfg, resume: bool, write: bool = True
) -> tuple[TrainCfg, int, Path | None]:
    """(config to use, first iteration, checkpoint to load). Never overwrites an existing run silently.

    ``write=False`` (torchrun ranks > 0) only reads: rank 0 creates the folder and its config.
    """
    if resume:
        saved = load_config(out)
        found = checkpoints(out)
        if not found:
            return saved, 0, None
        it, path = found[-1]
        return saved, it, path
    if not write:
        return cfg, 0, None
    if out.exists() and any(out.iterdir()):
        raise ConfigError(
            f"--out {out} exists and is not empty; pass --resume to continue it or choose a new folder"
        )
    out.mkdir(parents=True, exist_ok=True)
    save_config(out, cfg)
    return cfg, 0, None


def _rewrite_metrics(path: Path, upto: int) -> None:
    """Drop CSV rows past iteration ``upto`` (from the part of a killed run after its last checkpoint)."""
    if not path.is_file():
        return
    with path.open() as f:
        rows = list(csv.DictReader(f))
    keep = [r for r in rows if int(r["iteration"]) < upto]
    if not rows:
        return
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(keep)


class _MetricsCsv:
    """Append-only CSV with a fixed header taken from the first row."""

    def __init__(self, path: Path):
        self.path = path
        self.fields: list[str] | None = None
        if path.is_file():
            with path.open() as f:
                self.fields = next(csv.reader(f), None)

    def write(self, row: dict[str, float]) -> None:
        new = self.fields is None
        if new:
            self.fields = list(row)
        with self.path.open("a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=self.fields, extrasaction="ignore")
            if new:
                writer.writeheader()
            writer.writerow(row)
            f.flush()


def _collect(env, alg, obs, n_steps: int, reward_scale: float) -> tuple[object, dict[str, float]]:
    """One rollout of ``n_steps`` one-step episodes per env; returns the next obs and mean logs."""
    sums: dict[str, float] = defaultdict(float)
    with torch.inference_mode():
        for _ in range(n_steps):
            actions = alg.act(obs)
            obs, rewards, dones, extras = env.step(actions.to(env.device))
            alg.process_env_step(obs, rewards * reward_scale, dones, extras)
            for key, value in extras["log"].items():
                sums[key] += float(value.float().mean()) if torch.is_tensor(value) else float(value)
        alg.compute_returns(obs)
    return obs, {k: v / n_steps for k, v in sums.items()}


def _per_rank(cfg: TrainCfg) -> tuple[TrainCfg, bool]:
    """Under torchrun (WORLD_SIZE > 1) each rank runs on cuda:LOCAL_RANK with its own cloths (seed + rank).

    RSL-RL's runner then sets up NCCL and PPO averages the gradients; only rank 0 writes files.
    Returns the config for this rank and whether it is rank 0.
    """
    if int(os.getenv("WORLD_SIZE", "1")) == 1:
        return cfg, True
    rank, local = int(os.getenv("RANK", "0")), int(os.getenv("LOCAL_RANK", "0"))
    sim = replace(cfg.env.sim, device=f"cuda:{local}")
    return replace(cfg, env=replace(cfg.env, seed=cfg.env.seed + rank, sim=sim)), rank == 0


class _RunLog:
    """Rank 0's side effects: CSV row, TensorBoard scalars, atomic checkpoints."""

    def __init__(self, out: Path, start: int):
        from torch.utils.tensorboard import SummaryWriter

        _rewrite_metrics(out / METRICS_NAME, start)
        self.out = out
        self.metrics = _MetricsCsv(out / METRICS_NAME)
        self.writer = SummaryWriter(log_dir=str(out / "tb"), purge_step=start)

    def row(self, it: int, row: dict[str, float]) -> None:
        self.metrics.write(row)
        for key, value in row.items():
            if key != "iteration" and math.isfinite(value):
                self.writer.add_scalar(key, value, it)

    def save(self, it: int, alg) -> Path:
        path = self.out / f"model_{it}.pt"
        atomic_torch_save(path, {**alg.save(), "iter": it, "infos": None})
        return path

    def close(self) -> None:
        self.writer.close()


def train(cfg: TrainCfg, out: Path, *, resume: bool = False, progress: bool = True) -> Path:
    """Train (or resume) a run in ``out``; returns the path of the last checkpoint."""
    from clothfling.task.env import FlingEnv

    main = int(os.getenv("RANK", "0")) == 0
    cfg, start, ckpt_path = prepare_run_dir(out, cfg, resume, write=main)
    cfg, main = _per_rank(cfg)
    torch.manual_seed(cfg.seed)
    env = FlingEnv(cfg.env)
    runner = make_runner(env, cfg.ppo)
    alg = runner.alg
    if ckpt_path is not None:
        data = load_checkpoint(ckpt_path, str(env.device))
        try:
            alg.load(data, None, strict=True)
        except (RuntimeError, KeyError) as err:
            raise CheckpointError(f"{ckpt_path} does not match this run's networks: {err}") from err
        start = int(data["iter"]) + 1
    if runner.is_distributed:
        alg.broadcast_parameters()
    log = _RunLog(out, start) if main else None
    alg.train_mode()
    obs = env.get_observations().to(env.device)
    last = ckpt_path
    bar = tqdm(
        range(start, cfg.iterations),
        initial=start,
        total=cfg.iterations,
        disable=not (progress and main),
        desc="train",
        unit="it",
    )
    for it in bar:
        obs, logs = _collect(env, alg, obs, cfg.ppo.num_steps_per_env, cfg.ppo.reward_scale)
        losses = alg.update()
        row = {
            "iteration": it,
            "episodes": (it + 1) * env.num_envs * cfg.ppo.num_steps_per_env,
            "learning_rate": alg.learning_rate,
            "action_std": float(alg.get_policy().output_std.detach().mean()),
            **{f"loss/{k}": float(v) for k, v in losses.items()},
            **logs,
        }
        bar.set_postfix(
            reward=f"{logs.get('reward/total', float('nan')):.2f}",
            coverage=f"{logs.get('coverage/height_aware', float('nan')):.3f}",
        )
        if log is not None:
            log.row(it, row)
            if (it + 1) % cfg.save_every == 0 or it + 1 == cfg.iterations:
                last = log.save(it, alg)
    if log is not None:
        log.close()
    if last is None and main:
        raise CheckpointError(f"nothing to train: {out} is already at iteration {start} of {cfg.iterations}")
    return last

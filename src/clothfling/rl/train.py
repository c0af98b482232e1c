"""RSL-RL PPO on FlingEnv: the runner glue, logging, exact checkpoints, resume and interruption.

The PPO maths is RSL-RL's (``rsl_rl.algorithms.PPO`` built by ``OnPolicyRunner``). We drive its
act / process_env_step / compute_returns / update cycle ourselves, exactly as ``OnPolicyRunner.learn``
does, only to own the side effects: a progress bar, a CSV row per iteration, TensorBoard, and checkpoints
written atomically.

A checkpoint holds everything the rest of the run depends on -- weights, optimiser (with the adaptive
learning rate), observation normaliser, the RNG states of torch, numpy and python, the env's state
(``task.env_state``) and the per-env divergence counts -- so a run killed at any moment and resumed
with ``--resume`` ends bit-identical (CPU) to one never interrupted; it loses at most the iterations
since its last save, which it recomputes identically. SIGTERM and Ctrl-C save the last finished
iteration at once and raise ``TrainingInterrupted``.
One-step episodes: the env reports ``dones = 1`` every step and never ``time_outs``, so the GAE collapses
to A = r_T - V(s0) (paper Eq. 9).
"""

from __future__ import annotations

import contextlib
import io
import os
import signal
import threading
import time
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import torch
from tqdm import tqdm

from clothfling.atomic import failpoint
from clothfling.config import ConfigError, PpoCfg, TrainCfg
from clothfling.errors import TrainingInterrupted
from clothfling.rl.checkpoint import (
    CONFIG_NAME,
    POLICY_NAME,
    CheckpointError,
    checkpoints,
    config_difference,
    load_checkpoint,
    load_config,
    save_config,
)
from clothfling.rl.distributed import (
    Runner,
    check_in_sync,
    collective,
    init_process_group,
    leave,
    mean_over_ranks,
    rank_config,
    ranks_from_env,
    sum_over_ranks,
    with_rank_states,
    write_ranks,
)
from clothfling.rl.runlog import (
    METRICS_NAME,
    REPEAT_DIVERGENCE,
    RunLog,
    report_repeats,
    rewrite_metrics,
)
from clothfling.rl.state import capture, restore, seed_everything
from clothfling.runlock import LOCK_NAME, holding
from clothfling.task.memory import check_fits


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
            "schedule": "adaptive" if ppo.schedule == "adaptive" else "fixed",  # linear: set per iteration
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
                "learn_std": ppo.final_std == 0.0,
            },
        },
        "critic": dict(mlp),
    }


def make_runner(env, ppo: PpoCfg):
    """An ``OnPolicyRunner`` with no log dir: we do logging and saving ourselves.

    RSL-RL prints the networks on construction; that goes to stdout only with ``CLOTHFLING_VERBOSE=1``
    (``clothfling --verbose``) so that errors and results are not buried.
    """
    quiet = os.environ.get("CLOTHFLING_VERBOSE") != "1"
    with contextlib.redirect_stdout(io.StringIO()) if quiet else contextlib.nullcontext():
        return Runner(env, rsl_rl_cfg(ppo), log_dir=None, device=str(env.device))


# -- run folders ------------------------------------------------------------------------------------


def _is_leftover(path: Path) -> bool:
    """A temporary file of a write that was killed (``.<name>.<random>.tmp``), or the folder's lock
    (``runlock``, which tells a live writer from a dead one itself): never data."""
    return (path.name.startswith(".") and path.name.endswith(".tmp")) or path.name == LOCK_NAME


def _check_out(out: Path) -> None:
    """Refuse an --out that is a file, sits under a file, or is a non-empty folder; before writing."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file; pass a new folder for the run")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ConfigError(f"--out {out} is under {parent}, which is a file; pass a folder path")
            if not os.access(parent, os.W_OK):
                raise ConfigError(f"--out {out}: folder {parent} is not writable")
            break
    if out.is_dir() and any(not _is_leftover(p) for p in out.iterdir()):
        raise ConfigError(
            f"--out {out} exists and is not empty; pass --resume to continue it or choose a new folder"
        )


def _create_run_dir(out: Path, cfg: TrainCfg) -> None:
    """Make ``out`` and write its config; on failure (not writable, full disk) remove what was made."""
    first_new = next((p for p in [*reversed(out.parents), out] if not p.exists()), None)
    try:
        out.mkdir(parents=True, exist_ok=True)
        save_config(out, cfg)
    except BaseException:
        if first_new is not None:
            import shutil

            shutil.rmtree(first_new, ignore_errors=True)
        raise


def prepare_run_dir(
    out: Path, cfg: TrainCfg, resume: bool, write: bool = True
) -> tuple[TrainCfg, int, Path | None]:
    """(config to use, first iteration, checkpoint to load). Never overwrites an existing run silently.

    On resume ``cfg`` must equal the folder's config except ``iterations``, which may extend the run
    (``train`` updates config.json once the checkpoint has loaded). ``write=False`` (torchrun ranks > 0)
    only reads.
    """
    if resume:
        saved = load_config(out)
        diff = config_difference(saved, cfg)
        if diff:
            raise ConfigError(f"--resume {out}: the requested config differs from its {CONFIG_NAME} ({diff})")
        found = checkpoints(out)
        if not found and (out / POLICY_NAME).is_file():
            raise CheckpointError(
                f"--resume {out}: it holds only the actor-only {POLICY_NAME} (no critic or optimizer state "
                "to train on); train a new run with --out"
            )
        it, path = found[-1] if found else (-1, None)
        if it + 1 >= cfg.iterations:
            raise CheckpointError(
                f"nothing to train: {out} is already at iteration {it + 1} of {cfg.iterations}; "
                "pass --iterations N to extend it"
            )
        return cfg, it + 1, path
    if not write:
        return cfg, 0, None
    _check_out(out)
    _create_run_dir(out, cfg)
    return cfg, 0, None


# -- the rollout ----------------------------------------------------------------------------------


def scheduled_std(ppo: PpoCfg, it: int, iterations: int) -> float:
    """Iteration ``it``'s action std under ``ppo.final_std``'s linear schedule (> 0 only)."""
    frac = it / max(iterations - 1, 1)
    return ppo.init_std + (ppo.final_std - ppo.init_std) * frac


def scheduled_lr(ppo: PpoCfg, it: int, iterations: int) -> float:
    """Iteration ``it``'s learning rate under ``schedule = "linear"``: never 0, as in CleanRL."""
    return ppo.learning_rate * (1.0 - it / iterations)


def _apply_schedules(alg, ppo: PpoCfg, it: int, iterations: int) -> None:
    """Set this iteration's std and learning rate where the config fixes their schedules."""
    if ppo.final_std > 0.0:
        alg.get_policy().distribution.std_param.data.fill_(scheduled_std(ppo, it, iterations))
    if ppo.schedule == "linear":
        alg.learning_rate = scheduled_lr(ppo, it, iterations)
        for group in alg.optimizer.param_groups:
            group["lr"] = alg.learning_rate


def scheduled_front(cfg: TrainCfg, it: int) -> float:
    """Iteration ``it``'s DMP box front edge [m] under the reach curriculum (curriculum_front set only)."""
    end = cfg.env.dmp.x_range[1]
    if it >= cfg.curriculum_iterations:
        return end
    return cfg.curriculum_front + (end - cfg.curriculum_front) * it / cfg.curriculum_iterations


def _apply_curriculum(env, cfg: TrainCfg, it: int) -> dict[str, float]:
    """Narrow the env's DMP box to this iteration's front edge; returns the value to log (or nothing).

    Only ``decode_action`` reads the box, once per step, so swapping the env's config between
    iterations moves every later placement and nothing else."""
    if cfg.curriculum_front == 0.0:
        return {}
    dmp, front = cfg.env.dmp, scheduled_front(cfg, it)
    env.cfg = replace(env.cfg, dmp=replace(dmp, x_range=(dmp.x_range[0], front)))
    return {"curriculum/dmp_front": front}


def scheduled_speedup(cfg: TrainCfg, it: int) -> float:
    """Iteration ``it``'s ``env.limits_speedup`` under the limits curriculum (1 after its ramp)."""
    if cfg.limits_curriculum_start == 0.0 or it >= cfg.limits_curriculum_iterations:
        return cfg.env.limits_speedup
    start, end = cfg.limits_curriculum_start, cfg.env.limits_speedup
    return start + (end - start) * it / cfg.limits_curriculum_iterations


def _apply_limits_curriculum(env, cfg: TrainCfg, it: int) -> dict[str, float]:
    """Set the env's limits relaxation for iteration ``it``; returns the value to log (or nothing).
    Only ``FlingEnv._plan`` reads it, once per step, as the reach curriculum's box."""
    if cfg.limits_curriculum_start == 0.0:
        return {}
    speedup = scheduled_speedup(cfg, it)
    env.cfg = replace(env.cfg, limits_speedup=speedup)
    return {"curriculum/limits_speedup": speedup}


def _collect(env, alg, obs, n_steps: int, reward_scale: float):
    """One rollout of ``n_steps`` one-step episodes per env.

    Returns the next obs, the mean logs, and (E,) int64 divergences per env in this rollout.
    """
    sums: dict[str, float] = defaultdict(float)
    diverged = torch.zeros(env.num_envs, dtype=torch.long)
    with torch.inference_mode():
        for _ in range(n_steps):
            actions = alg.act(obs)
            obs, rewards, dones, extras = env.step(actions.to(env.device))
            failpoint("rollout")
            alg.process_env_step(obs, rewards * reward_scale, dones, extras)
            diverged += env.last.diverged.cpu().long()
            for key, value in extras["log"].items():
                sums[key] += float(value.float().mean()) if torch.is_tensor(value) else float(value)
        alg.compute_returns(obs)
    return obs, {k: v / n_steps for k, v in sums.items()}, diverged


def repeats(divergence: torch.Tensor) -> torch.Tensor:
    """How many envs diverged at least ``REPEAT_DIVERGENCE`` times (a count, for the log)."""
    return (divergence >= REPEAT_DIVERGENCE).sum()


def _prepare_in_rank_order(out: Path, cfg: TrainCfg, resume: bool, ranks):
    """``prepare_run_dir`` on rank 0 first (it checks and makes the folder), then on the other ranks,
    which only read: no rank sees a half-made folder."""
    if ranks.main:
        prepared = prepare_run_dir(out, cfg, resume, write=True)
    if ranks.distributed:
        collective(torch.distributed.barrier)
    return prepared if ranks.main else prepare_run_dir(out, cfg, resume, write=False)


# -- side effects of rank 0 -------------------------------------------------------------------------


@contextlib.contextmanager
def _interruptible():
    """SIGTERM and SIGINT raise KeyboardInterrupt in the training loop; yields the signal seen."""
    seen: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield seen
        return

    def handler(signum, frame):
        seen.append(signum)
        raise KeyboardInterrupt

    old = {s: signal.signal(s, handler) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield seen
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _save_on_interrupt(log: RunLog | None, state: dict, lengths: torch.Tensor) -> Path | None:
    """Write the last finished iteration (signals ignored meanwhile) and trim the CSV to it."""
    if log is None:
        return None
    old = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        if state["iter"] > log.saved_it:
            log.save(state, lengths)
        rewrite_metrics(log.out / METRICS_NAME, log.saved_it + 1)
        log.close()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return log.out / f"model_{log.saved_it}.pt" if log.saved_it >= 0 else None


def _install_update_failpoint(alg) -> None:
    """Test hook: ``CLOTHFLING_FAULT=update@n`` kills the process at the n-th optimiser step."""
    if os.environ.get("CLOTHFLING_FAULT", "").startswith("update"):
        alg.optimizer.register_step_post_hook(lambda *_: failpoint("update"))


def train(
    cfg: TrainCfg,
    out: Path,
    *,
    resume: bool = False,
    progress: bool = True,
    env_hook=None,
    logger: str = "tensorboard",
) -> Path:
    """Train (or resume) a run in ``out``; returns the path of the last checkpoint.

    ``logger`` "wandb" also sends the scalars to Weights & Biases through RSL-RL's ``WandbLogWriter``
    (project ``$WANDB_PROJECT``, default "clothfling"; ``WANDB_MODE=offline`` keeps them local); the
    TensorBoard events and metrics.csv are written either way. It is not part of the config: where
    scalars go does not change a run, and a resume may log elsewhere.

    ``env_hook(env)`` runs once after the env is built (tests use it to poison the cloth backend).
    Raises ``TrainingInterrupted`` after saving when SIGTERM or Ctrl-C arrives. The writing process
    (rank 0) holds the folder's lock throughout (``clothfling.runlock``): a second writer is refused.
    """
    ranks = ranks_from_env()
    check_fits(cfg.env)  # before the run folder is made: a batch that cannot fit leaves nothing behind
    if not ranks.main:
        return _train(cfg, out, resume, progress, env_hook, logger, ranks)
    if resume:
        load_config(out)  # a missing or broken folder is its own one-line error, before any lock
    elif not out.is_dir():
        _check_out(out)  # a file or an unwritable parent; a folder's emptiness is checked under the lock
    with holding(out):
        return _train(cfg, out, resume, progress, env_hook, logger, ranks)


def _train(cfg: TrainCfg, out: Path, resume: bool, progress: bool, env_hook, logger: str, ranks) -> Path:
    """``train``'s loop, under the lock."""
    from clothfling.task.env import FlingEnv

    main = ranks.main
    init_process_group(ranks, rank_config(cfg, ranks).env.sim.device)
    cfg, start, ckpt_path = _prepare_in_rank_order(out, cfg, resume, ranks)
    run_cfg = cfg
    cfg = rank_config(cfg, ranks)
    seed_everything(cfg.seed)
    env = FlingEnv(cfg.env)
    if env_hook is not None:
        env_hook(env)
    runner = make_runner(env, cfg.ppo)
    alg = runner.alg
    divergence = torch.zeros(env.num_envs, dtype=torch.long)  # (E,) diverged episodes per env so far
    if ckpt_path is not None:
        data = load_checkpoint(ckpt_path, str(env.device), expect=run_cfg)
        restore(data, ckpt_path, alg, env, divergence, ranks)
        start = int(data["iter"]) + 1
    if start >= cfg.iterations:
        raise CheckpointError(f"nothing to train: {out} is already at iteration {start} of {cfg.iterations}")
    if resume and main and load_config(out).iterations != run_cfg.iterations:
        save_config(out, run_cfg)  # an extended run's folder says what it was asked to do
    if runner.is_distributed:
        collective(alg.broadcast_parameters)
        write_ranks(out, cfg, ranks)
    _install_update_failpoint(alg)
    log = RunLog(out, start, logger) if main else None
    alg.train_mode()
    obs = env.get_observations().to(env.device)
    state = with_rank_states(capture(start - 1, alg, env, run_cfg, divergence), ranks)
    last = ckpt_path
    with _interruptible() as seen:
        try:
            bar = tqdm(
                range(start, cfg.iterations),
                initial=start,
                total=cfg.iterations,
                disable=not (progress and main),
                desc="train",
                unit="it",
            )
            for it in bar:
                _apply_schedules(alg, cfg.ppo, it, cfg.iterations)
                curriculum = _apply_curriculum(env, cfg, it) | _apply_limits_curriculum(env, cfg, it)
                steps = cfg.ppo.num_steps_per_env
                t0 = time.perf_counter()
                obs, logs, div_it = collective(_collect, env, alg, obs, steps, cfg.ppo.reward_scale)
                t1 = time.perf_counter()
                losses = collective(alg.update)
                check_in_sync(alg, ranks, it)
                seconds = {"collect_s": t1 - t0, "update_s": time.perf_counter() - t1}
                before = divergence.clone()
                divergence += div_it
                logs = mean_over_ranks(logs, ranks, env.device)
                row = {
                    "iteration": it,
                    "episodes": (it + 1) * env.num_envs * steps * ranks.world_size,
                    "learning_rate": alg.learning_rate,
                    "action_std": float(alg.get_policy().output_std.detach().mean()),
                    **{f"loss/{k}": float(v) for k, v in losses.items()},
                    **logs,
                    **curriculum,
                    "diverged/episodes": float(sum_over_ranks(div_it.sum(), ranks)),
                    "diverged/repeat_envs": float(sum_over_ranks(repeats(divergence), ranks)),
                }
                bar.set_postfix(
                    reward=f"{logs.get('reward/total', float('nan')):.2f}",
                    coverage=f"{logs.get('coverage/height_aware', float('nan')):.3f}",
                )
                if log is not None:
                    report_repeats(before, divergence, env.lengths)
                    log.row(it, row)  # before the capture: a saved iteration always has its row
                    log.timing(it, seconds)
                due = (it + 1) % cfg.save_every == 0 or it + 1 == cfg.iterations
                if due or not ranks.distributed:  # ranks' states are gathered only for a checkpoint
                    state = with_rank_states(capture(it, alg, env, run_cfg, divergence), ranks)
                if log is not None and due:
                    last = log.save(state, env.lengths)
        except KeyboardInterrupt:
            signum = seen[-1] if seen else signal.SIGINT
            raise TrainingInterrupted(signum, _save_on_interrupt(log, state, env.lengths), out) from None
    if log is not None:
        log.close()
    leave(ranks)
    return last

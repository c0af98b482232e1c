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
import csv
import io
import json
import math
import os
import random
import signal
import sys
import threading
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from clothfling.atomic import atomic_torch_save, atomic_write_text, failpoint
from clothfling.config import ConfigError, PpoCfg, TrainCfg
from clothfling.rl.checkpoint import (
    CONFIG_NAME,
    CheckpointError,
    checkpoints,
    config_difference,
    config_json,
    load_checkpoint,
    load_config,
    load_weights,
    save_config,
)

METRICS_NAME = "metrics.csv"
DIVERGENCE_NAME = "divergence.json"
REPEAT_DIVERGENCE = 3
"""An env whose simulation diverged this many times is reported by id (a cloth the solver cannot hold)."""
CHECKPOINT_FORMAT = 2


class TrainingInterrupted(Exception):
    """SIGTERM or Ctrl-C stopped training; ``checkpoint`` holds the last finished iteration (or None)."""

    def __init__(self, signum: int, checkpoint: Path | None, out: Path):
        self.signum, self.checkpoint, self.out = signum, checkpoint, out
        name = signal.Signals(signum).name
        saved = f"final checkpoint {checkpoint}" if checkpoint else "no iteration had finished"
        super().__init__(f"{name}: training stopped; {saved}; continue with --resume {out}")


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
    """An ``OnPolicyRunner`` with no log dir: we do logging and saving ourselves.

    RSL-RL prints the networks on construction; that goes to stdout only with ``CLOTHFLING_VERBOSE=1``
    (``clothfling --verbose``) so that errors and results are not buried.
    """
    from rsl_rl.runners import OnPolicyRunner

    quiet = os.environ.get("CLOTHFLING_VERBOSE") != "1"
    with contextlib.redirect_stdout(io.StringIO()) if quiet else contextlib.nullcontext():
        return OnPolicyRunner(env, rsl_rl_cfg(ppo), log_dir=None, device=str(env.device))


# -- run folders ------------------------------------------------------------------------------------


def _is_leftover(path: Path) -> bool:
    """A temporary file of a write that was killed (``.<name>.<random>.tmp``): never data."""
    return path.name.startswith(".") and path.name.endswith(".tmp")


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


def _read_rows(path: Path) -> tuple[list[str] | None, list[dict]]:
    """(header, complete rows) of a metrics CSV; a row cut short by a kill is dropped, not an error."""
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        rows = []
        for r in reader:
            try:
                int(r["iteration"])
            except (TypeError, ValueError, KeyError):
                continue
            if None in r.values() or None in r:
                continue
            rows.append(r)
        return reader.fieldnames, rows


def _rewrite_metrics(path: Path, upto: int) -> None:
    """Keep CSV rows of iterations < ``upto`` (a killed run's rows past its checkpoint are recomputed)."""
    if not path.is_file():
        return
    fields, rows = _read_rows(path)
    keep = [r for r in rows if int(r["iteration"]) < upto]
    if fields is None or (len(keep) == len(rows) and path.read_text().endswith("\n")):
        return
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields)
    writer.writeheader()
    writer.writerows(keep)
    atomic_write_text(path, buf.getvalue())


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
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=self.fields, extrasaction="ignore")
        if new:
            writer.writeheader()
        writer.writerow(row)
        with self.path.open("a", newline="") as f:
            f.write(buf.getvalue())  # one write: a kill leaves whole rows or a cut last row, never mixed


# -- the rollout ----------------------------------------------------------------------------------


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


# -- exact state: RNGs, env, optimiser ------------------------------------------------------------


def seed_everything(seed: int) -> None:
    """The one place a run is seeded: torch, numpy and python (the env has its own generator)."""
    torch.manual_seed(seed)
    np.random.seed(seed)  # noqa: NPY002 (the global state third-party code draws from)
    random.seed(seed)


def rng_state(device: torch.device) -> dict:
    """torch (and CUDA), numpy and python RNG states as weights_only-loadable values."""
    _, keys, pos, has_gauss, cached = np.random.get_state()  # noqa: NPY002 (the global state libraries use)
    state = {
        "torch": torch.get_rng_state(),
        "numpy": {
            "keys": torch.from_numpy(keys.astype(np.int64)),
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "cached": float(cached),
        },
        "python": random.getstate(),
    }
    if device.type == "cuda":
        state["cuda"] = torch.cuda.get_rng_state(device)
    return state


def set_rng_state(state: dict, device: torch.device) -> None:
    """Inverse of ``rng_state``."""
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    keys = n["keys"].numpy().astype(np.uint32)
    np.random.set_state(("MT19937", keys, n["pos"], n["has_gauss"], n["cached"]))  # noqa: NPY002
    random.setstate(state["python"])
    if device.type == "cuda" and "cuda" in state:
        torch.cuda.set_rng_state(state["cuda"], device)


def _frozen(obj):
    """A deep copy of nested state (tensors cloned to CPU): later training steps cannot change it."""
    if torch.is_tensor(obj):
        return obj.detach().to("cpu", copy=True)
    if isinstance(obj, dict):
        return {k: _frozen(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(_frozen(v) for v in obj)
    return obj


def capture(it: int, alg, env, cfg: TrainCfg, divergence: torch.Tensor) -> dict:
    """The full checkpoint after iteration ``it``: what RSL-RL saves plus all a bit-exact resume needs."""
    from clothfling.task.env_state import env_state

    return _frozen(
        {
            **alg.save(),
            "iter": it,
            "infos": None,
            "clothfling": {
                "format": CHECKPOINT_FORMAT,
                "config": config_json(cfg),
                "learning_rate": float(alg.learning_rate),
                "rng": rng_state(env.device),
                "env": env_state(env),
                "divergence": divergence,
            },
        }
    )


def _restore(data: dict, path: Path, alg, env, divergence: torch.Tensor) -> None:
    """Put a checkpoint's full state back (weights, optimiser, lr, RNGs, env, divergence counts)."""
    from clothfling.task.env_state import load_env_state

    load_weights(alg, data, path)
    extra = data.get("clothfling")
    if not isinstance(extra, dict):
        tqdm.write(f"clothfling: warning: {path} has no RNG or env state; the resume is not bit-exact")
        return
    try:
        load_env_state(env, extra["env"])
        set_rng_state(extra["rng"], env.device)
        alg.learning_rate = float(extra["learning_rate"])
        divergence.copy_(extra["divergence"])
    except (KeyError, TypeError, ValueError, RuntimeError) as err:
        raise CheckpointError(f"checkpoint {path} has an unusable resume state: {err}") from err


# -- side effects of rank 0 -------------------------------------------------------------------------


class _RunLog:
    """Rank 0's side effects: CSV row, TensorBoard scalars, atomic checkpoints, divergence report."""

    def __init__(self, out: Path, start: int):
        from torch.utils.tensorboard import SummaryWriter

        for leftover in out.glob(".*.tmp"):  # temporary files of writes that a kill cut short
            leftover.unlink(missing_ok=True)
        _rewrite_metrics(out / METRICS_NAME, start)
        self.out = out
        self.metrics = _MetricsCsv(out / METRICS_NAME)
        self.writer = SummaryWriter(log_dir=str(out / "tb"), purge_step=start)
        self.saved_it = start - 1

    def row(self, it: int, row: dict[str, float]) -> None:
        self.metrics.write(row)
        for key, value in row.items():
            if key != "iteration" and math.isfinite(value):
                self.writer.add_scalar(key, value, it)

    def save(self, state: dict, lengths: torch.Tensor) -> Path:
        it = state["iter"]
        path = self.out / f"model_{it}.pt"
        divergence = state["clothfling"]["divergence"]
        if divergence.any():
            atomic_write_text(self.out / DIVERGENCE_NAME, _divergence_json(it, divergence, lengths))
        atomic_torch_save(path, state)
        self.saved_it = it
        return path

    def close(self) -> None:
        self.writer.close()


def _divergence_json(it: int, counts: torch.Tensor, lengths: torch.Tensor) -> str:
    """Per-env divergence counts up to iteration ``it``; the repeat offenders by id and cloth length."""
    ids = counts.nonzero().flatten().tolist()
    repeated = [i for i in ids if counts[i] >= REPEAT_DIVERGENCE]
    return json.dumps(
        {
            "iteration": it,
            "threshold": REPEAT_DIVERGENCE,
            "counts": {str(i): int(counts[i]) for i in ids},
            "repeated": [{"env": i, "count": int(counts[i]), "length": float(lengths[i])} for i in repeated],
        },
        indent=2,
    )


def _report_repeats(before: torch.Tensor, after: torch.Tensor, lengths: torch.Tensor) -> None:
    """One warning line per env that has just diverged for the REPEAT_DIVERGENCE-th time."""
    new = ((before < REPEAT_DIVERGENCE) & (after >= REPEAT_DIVERGENCE)).nonzero().flatten().tolist()
    for i in new:
        tqdm.write(
            f"clothfling: warning: env {i} (cloth length {float(lengths[i]):.3f} m) diverged "
            f"{int(after[i])} times; see {DIVERGENCE_NAME}",
            file=sys.stderr,
        )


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


def _save_on_interrupt(log: _RunLog | None, state: dict, lengths: torch.Tensor) -> Path | None:
    """Write the last finished iteration (signals ignored meanwhile) and trim the CSV to it."""
    if log is None:
        return None
    old = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        if state["iter"] > log.saved_it:
            log.save(state, lengths)
        _rewrite_metrics(log.out / METRICS_NAME, log.saved_it + 1)
        log.close()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return log.out / f"model_{log.saved_it}.pt" if log.saved_it >= 0 else None


def _install_update_failpoint(alg) -> None:
    """Test hook: ``CLOTHFLING_FAULT=update@n`` kills the process at the n-th optimiser step."""
    if os.environ.get("CLOTHFLING_FAULT", "").startswith("update"):
        alg.optimizer.register_step_post_hook(lambda *_: failpoint("update"))


def train(cfg: TrainCfg, out: Path, *, resume: bool = False, progress: bool = True, env_hook=None) -> Path:
    """Train (or resume) a run in ``out``; returns the path of the last checkpoint.

    ``env_hook(env)`` runs once after the env is built (tests use it to poison the cloth backend).
    Raises ``TrainingInterrupted`` after saving when SIGTERM or Ctrl-C arrives.
    """
    from clothfling.task.env import FlingEnv

    main = int(os.getenv("RANK", "0")) == 0
    cfg, start, ckpt_path = prepare_run_dir(out, cfg, resume, write=main)
    run_cfg = cfg
    cfg, main = _per_rank(cfg)
    seed_everything(cfg.seed)
    env = FlingEnv(cfg.env)
    if env_hook is not None:
        env_hook(env)
    runner = make_runner(env, cfg.ppo)
    alg = runner.alg
    divergence = torch.zeros(env.num_envs, dtype=torch.long)  # (E,) diverged episodes per env so far
    if ckpt_path is not None:
        data = load_checkpoint(ckpt_path, str(env.device), expect=run_cfg)
        _restore(data, ckpt_path, alg, env, divergence)
        start = int(data["iter"]) + 1
    if start >= cfg.iterations:
        raise CheckpointError(f"nothing to train: {out} is already at iteration {start} of {cfg.iterations}")
    if resume and main and load_config(out).iterations != run_cfg.iterations:
        save_config(out, run_cfg)  # an extended run's folder says what it was asked to do
    if runner.is_distributed:
        alg.broadcast_parameters()
    _install_update_failpoint(alg)
    log = _RunLog(out, start) if main else None
    alg.train_mode()
    obs = env.get_observations().to(env.device)
    state = capture(start - 1, alg, env, run_cfg, divergence)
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
                obs, logs, div_it = _collect(env, alg, obs, cfg.ppo.num_steps_per_env, cfg.ppo.reward_scale)
                losses = alg.update()
                before = divergence.clone()
                divergence += div_it
                row = {
                    "iteration": it,
                    "episodes": (it + 1) * env.num_envs * cfg.ppo.num_steps_per_env,
                    "learning_rate": alg.learning_rate,
                    "action_std": float(alg.get_policy().output_std.detach().mean()),
                    **{f"loss/{k}": float(v) for k, v in losses.items()},
                    **logs,
                    "diverged/episodes": float(div_it.sum()),
                    "diverged/repeat_envs": float((divergence >= REPEAT_DIVERGENCE).sum()),
                }
                bar.set_postfix(
                    reward=f"{logs.get('reward/total', float('nan')):.2f}",
                    coverage=f"{logs.get('coverage/height_aware', float('nan')):.3f}",
                )
                if log is not None:
                    _report_repeats(before, divergence, env.lengths)
                    log.row(it, row)  # before the capture: a saved iteration always has its row
                state = capture(it, alg, env, run_cfg, divergence)
                due = (it + 1) % cfg.save_every == 0 or it + 1 == cfg.iterations
                if log is not None and due:
                    last = log.save(state, env.lengths)
        except KeyboardInterrupt:
            signum = seen[-1] if seen else signal.SIGINT
            raise TrainingInterrupted(signum, _save_on_interrupt(log, state, env.lengths), out) from None
    if log is not None:
        log.close()
    return last

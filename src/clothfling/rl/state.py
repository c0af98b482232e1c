"""The exact state of a training run: what a checkpoint holds beyond RSL-RL's own save, so that a resume
continues bit for bit (CPU): the RNG states of torch (and CUDA), numpy and python, the env's
between-step state (``task.env_state``), the learning rate and the per-env divergence counts.
"""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from clothfling.config import TrainCfg
from clothfling.rl.checkpoint import CheckpointError, config_json, load_weights
from clothfling.rl.distributed import Ranks, rank_state

CHECKPOINT_FORMAT = 2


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


def frozen(obj):
    """A deep copy of nested state (tensors cloned to CPU): later training steps cannot change it."""
    if torch.is_tensor(obj):
        return obj.detach().to("cpu", copy=True)
    if isinstance(obj, dict):
        return {k: frozen(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(frozen(v) for v in obj)
    return obj


def capture(it: int, alg, env, cfg: TrainCfg, divergence: torch.Tensor) -> dict:
    """The full checkpoint after iteration ``it``: what RSL-RL saves plus all a bit-exact resume needs."""
    from clothfling.task.env_state import env_state

    return frozen(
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


def restore(data: dict, path: Path, alg, env, divergence: torch.Tensor, ranks: Ranks | None = None) -> None:
    """Put a checkpoint's full state back (weights, optimiser, lr, RNGs, env, divergence counts); a
    distributed run's checkpoint gives each rank its own RNG, env and divergence state."""
    from clothfling.task.env_state import load_env_state

    load_weights(alg, data, path)
    extra = data.get("clothfling")
    if not isinstance(extra, dict):
        tqdm.write(f"clothfling: warning: {path} has no RNG or env state; the resume is not bit-exact")
        return
    extra = rank_state(extra, ranks or Ranks(), path)
    try:
        load_env_state(env, extra["env"])
        set_rng_state(extra["rng"], env.device)
        alg.learning_rate = float(extra["learning_rate"])
        divergence.copy_(extra["divergence"])
    except (KeyError, TypeError, ValueError, RuntimeError) as err:
        raise CheckpointError(f"checkpoint {path} has an unusable resume state: {err}") from err

"""Run folders, configs and checkpoints: strict reading, safe loading, one-line errors.

A run folder holds ``config.json`` (the resolved TrainCfg), ``model_<it>.pt`` checkpoints, ``metrics.csv``
and TensorBoard events; a shipped one may hold only ``policy.pt``, the actor-only file (``policy_record``)
that eval, export and play read, a seventh of a training checkpoint.

Everything here is read as untrusted input (a user points ``eval`` at files they downloaded): configs are
parsed strictly (no missing, unknown, mistyped or non-finite field), checkpoints are loaded with
``weights_only=True`` (no pickled code runs) and checked against the run's config and networks. Every
failure is a ``CheckpointError`` or ``ConfigError`` whose one-line message names the file and the field,
so the CLI can print it and exit 2. Writes go through ``clothfling.atomic``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import re
from pathlib import Path
from typing import Any

import torch

from clothfling.atomic import atomic_torch_save, atomic_write_text
from clothfling.config import ConfigError, TrainCfg
from clothfling.config.io import config_json, parse_config
from clothfling.errors import CheckpointError

_CKPT = re.compile(r"^model_(\d+)\.pt$")
CONFIG_NAME = "config.json"
POLICY_NAME = "policy.pt"
POLICY_FORMAT = "clothfling-policy"
NEEDED_KEYS = ("actor_state_dict", "critic_state_dict", "optimizer_state_dict", "iter")
POLICY_KEYS = ("actor_state_dict", "iter")
RESUMABLE = ("iterations",)
"""TrainCfg fields a resume may change (extending a run); every other field must match the checkpoint's."""
# -- configs -----------------------------------------------------------------------------------------


def save_config(run_dir: Path, cfg: TrainCfg) -> None:
    atomic_write_text(run_dir / CONFIG_NAME, config_json(cfg))


def load_config(run_dir: Path) -> TrainCfg:
    """The TrainCfg saved in ``run_dir``; a one-line error if it is missing, unreadable or invalid."""
    path = run_dir / CONFIG_NAME
    if not run_dir.exists():
        raise CheckpointError(f"run folder {run_dir} does not exist")
    if not run_dir.is_dir():
        raise CheckpointError(f"{run_dir} is not a run folder (it is a file); pass the folder")
    if not path.is_file():
        raise CheckpointError(f"{run_dir} is not a clothfling run folder: {CONFIG_NAME} is missing")
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(f"{path} is not valid JSON (not UTF-8 text at byte {err.start})") from err
    return parse_config(text, str(path))


def config_difference(a: TrainCfg, b: TrainCfg, ignore: tuple[str, ...] = RESUMABLE) -> str | None:
    """The first field (dotted) where two configs differ, with both values, or None."""

    def walk(x: Any, y: Any, prefix: str) -> str | None:
        if dataclasses.is_dataclass(x):
            for f in dataclasses.fields(x):
                name = f"{prefix}{f.name}"
                if name in ignore:
                    continue
                found = walk(getattr(x, f.name), getattr(y, f.name), f"{name}.")
                if found:
                    return found
            return None
        return None if x == y else f"{prefix[:-1]} = {x!r} vs {y!r}"

    return walk(a, b, "")


# -- run folders and checkpoint files ---------------------------------------------------------------


def checkpoints(run_dir: Path) -> list[tuple[int, Path]]:
    """All ``model_<it>.pt`` in ``run_dir``, oldest first (temporary files of a killed save are not)."""
    found = [(int(m.group(1)), p) for p in run_dir.glob("model_*.pt") if (m := _CKPT.match(p.name))]
    return sorted(found)


def resolve_checkpoint(path: Path) -> tuple[Path, Path]:
    """(run_dir, checkpoint) from a run folder (its latest checkpoint, else its ``policy.pt``) or a file."""
    if path.is_dir():
        found = checkpoints(path)
        if found:
            return path, found[-1][1]
        if (path / POLICY_NAME).is_file():
            return path, path / POLICY_NAME
        if (path / CONFIG_NAME).is_file():
            raise CheckpointError(
                f"{path} holds no weights (no model_<iteration>.pt or {POLICY_NAME}: a research run ships "
                f"its config, metrics and evals only); re-make it with "
                f"clothfling train --config {path / CONFIG_NAME} --out NEW_FOLDER"
            )
        raise CheckpointError(f"no model_<iteration>.pt checkpoint or {POLICY_NAME} in {path}")
    if path.is_file():
        return path.parent, path
    raise CheckpointError(f"checkpoint path {path} does not exist")


def trained_iterations(run_dir: Path) -> int:
    """Iterations a run folder has trained: its latest checkpoint's, else its policy file's, else 0."""
    found = checkpoints(run_dir)
    if found:
        return found[-1][0] + 1
    policy = run_dir / POLICY_NAME
    return load_checkpoint(policy, "cpu", actor_only=True)["iter"] + 1 if policy.is_file() else 0


def _read_error(path: Path, err: Exception) -> CheckpointError:
    """One line for why torch could not read ``path``: unsafe pickle, truncated zip, or not torch at all."""
    text = str(err)
    found = re.search(r"[Uu]nsupported (?:global: )?GLOBAL ([\w.]+)", text)
    if found:
        what = f" ({found.group(1)})"
        return CheckpointError(
            f"checkpoint {path} holds pickled Python objects{what} that could run code; refused "
            "(checkpoints are loaded with weights_only=True: tensors and plain containers only)"
        )
    with path.open("rb") as f:
        zipped = f.read(4) == b"PK\x03\x04"
    if zipped:
        return CheckpointError(f"checkpoint {path} is truncated or corrupt (an incomplete torch zip archive)")
    return CheckpointError(
        f"{path} is not a torch checkpoint (expected a model_<it>.pt written by clothfling)"
    )


def is_policy_file(data: Any) -> bool:
    return isinstance(data, dict) and data.get("format") == POLICY_FORMAT


def _check_structure(path: Path, data: Any, actor_only: bool) -> dict:
    """The checkpoint dict, or a one-line error saying which key or value is wrong."""
    policy = is_policy_file(data)
    if policy and not actor_only:
        raise CheckpointError(
            f"{path} is an actor-only policy file; resuming needs a model_<it>.pt training checkpoint "
            "(with critic and optimizer state)"
        )
    need = POLICY_KEYS if policy else NEEDED_KEYS
    if not isinstance(data, dict) or not set(need) <= set(data):
        raise CheckpointError(
            f"{path} is not a clothfling/RSL-RL checkpoint (needs keys {sorted(NEEDED_KEYS)})"
        )
    for key in ("actor_state_dict",) if policy else ("actor_state_dict", "critic_state_dict"):
        sd = data[key]
        if not isinstance(sd, dict) or not all(torch.is_tensor(v) for v in sd.values()):
            raise CheckpointError(f"{path}: {key} must map parameter names to tensors")
    it = data["iter"]
    if not isinstance(it, int) or isinstance(it, bool) or it < 0:
        raise CheckpointError(f"{path}: iter = {it!r}; allowed an integer >= 0")
    return data


def load_checkpoint(
    path: Path, device: str, expect: TrainCfg | None = None, *, actor_only: bool = False
) -> dict:
    """Load a checkpoint with ``weights_only=True`` and check it; every failure is one CheckpointError.

    ``expect``: the run folder's config; a checkpoint that stored another config is refused, so that
    weights trained on one setup are never evaluated or resumed under another by mistake.
    ``actor_only``: the caller reads only the actor (eval, export, play), so a ``policy.pt`` will do.
    """
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    if path.stat().st_size == 0:
        raise CheckpointError(f"checkpoint {path} is empty (0 bytes)")
    try:
        data = torch.load(path, map_location=device, weights_only=True)
    except Exception as err:  # torch raises several types for corrupt or unsafe files
        raise _read_error(path, err) from err
    data = _check_structure(path, data, actor_only)
    stored = data.get("clothfling", {}).get("config") if isinstance(data.get("clothfling"), dict) else None
    if expect is not None and stored is not None:
        try:
            theirs = parse_config(stored, f"{path} (its stored config)")
        except ConfigError as err:
            raise CheckpointError(str(err)) from err
        diff = config_difference(theirs, expect)
        if diff:
            raise CheckpointError(
                f"checkpoint {path} was trained with another config than its run folder's {CONFIG_NAME} "
                f"({diff} in checkpoint vs folder); use the run folder it came from"
            )
    return data


def policy_record(data: dict) -> dict:
    """The actor-only subset of a checkpoint: the actor (with its observation normaliser), the iteration
    and the config it was trained with, and none of the critic, optimizer and resume state that make a
    training checkpoint seven times larger."""
    stored = data.get("clothfling", {}).get("config")
    return {
        "format": POLICY_FORMAT,
        "actor_state_dict": data["actor_state_dict"],
        "iter": data["iter"],
        "clothfling": {} if stored is None else {"config": stored},
    }


def save_policy(checkpoint: Path, out: Path, expect: TrainCfg | None = None) -> Path:
    """Write ``checkpoint``'s actor-only policy file to ``out`` (atomically)."""
    atomic_torch_save(out, policy_record(load_checkpoint(checkpoint, "cpu", expect, actor_only=True)))
    return out


def actor_sha256(data: dict) -> str:
    """SHA-256 of the actor's tensors (names, dtypes, shapes, bytes): the same for a training checkpoint
    and the policy file made from it, so an eval is matched to the weights, not to the container."""
    h = hashlib.sha256()
    for name, value in sorted(data["actor_state_dict"].items()):
        t = value.detach().cpu().contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.numpy().tobytes())
    return h.hexdigest()


def load_weights(alg, data: dict, path: Path, *, actor_only: bool = False) -> None:
    """Load ``data`` into RSL-RL PPO ``alg``; another architecture gives one line naming the tensor."""
    parts = [("actor_state_dict", alg.get_policy())]
    if not actor_only:
        parts.append(("critic_state_dict", alg.critic))
    for key, module in parts:
        own, theirs = module.state_dict(), data[key]
        for name in sorted(set(own) | set(theirs)):
            if name not in theirs or name not in own:
                side = "lacks" if name not in theirs else "has an extra"
                raise CheckpointError(
                    f"checkpoint {path} is of another architecture: its {key} {side} tensor {name!r} "
                    "(the run's config.json sets ppo.hidden_dims and ppo.obs_normalization)"
                )
            if own[name].shape != theirs[name].shape:
                raise CheckpointError(
                    f"checkpoint {path} is of another architecture: {key}[{name!r}] has shape "
                    f"{tuple(theirs[name].shape)}, the run's networks need {tuple(own[name].shape)} "
                    "(set by config.json's ppo.hidden_dims)"
                )
    try:
        alg.load(data, {"actor": True} if actor_only else None, strict=True)
    except (RuntimeError, KeyError, ValueError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise CheckpointError(f"checkpoint {path} does not match the run's networks: {first}") from err


__all__ = [
    "CONFIG_NAME",
    "POLICY_NAME",
    "actor_sha256",
    "CheckpointError",
    "checkpoints",
    "config_difference",
    "config_json",
    "load_checkpoint",
    "load_config",
    "load_weights",
    "parse_config",
    "policy_record",
    "resolve_checkpoint",
    "save_config",
    "save_policy",
    "trained_iterations",
]

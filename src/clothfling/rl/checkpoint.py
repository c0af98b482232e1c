"""Run folders, atomic writes and safe checkpoint loading.

A run folder holds ``config.json`` (the resolved TrainCfg), ``model_<it>.pt`` checkpoints, ``metrics.csv``
and TensorBoard events. Checkpoints and configs go through ``clothfling.atomic``.
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path
from typing import Any

import torch

from clothfling.atomic import atomic_write_text
from clothfling.config import (
    ClothCfg,
    CoverageCfg,
    DmpCfg,
    EnvCfg,
    PpoCfg,
    ProbeCfg,
    RewardCfg,
    RobotCfg,
    SimCfg,
    TrainCfg,
)

_CKPT = re.compile(r"^model_(\d+)\.pt$")
CONFIG_NAME = "config.json"


class CheckpointError(RuntimeError):
    """A missing, corrupt or mismatched checkpoint or run folder."""


def save_config(run_dir: Path, cfg: TrainCfg) -> None:
    atomic_write_text(run_dir / CONFIG_NAME, json.dumps(dataclasses.asdict(cfg), indent=2))


def _build(cls: type, data: dict) -> Any:
    """Rebuild a (nested) config dataclass from ``asdict`` output; lists become tuples again."""
    nested = {
        "cloth": ClothCfg,
        "sim": SimCfg,
        "robot": RobotCfg,
        "dmp": DmpCfg,
        "probe": ProbeCfg,
        "reward": RewardCfg,
        "coverage": CoverageCfg,
        "env": EnvCfg,
        "ppo": PpoCfg,
    }
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise CheckpointError(f"config has unknown fields {sorted(unknown)} for {cls.__name__}")
    kwargs = {}
    for key, value in data.items():
        if key in nested and isinstance(value, dict):
            kwargs[key] = _build(nested[key], value)
        else:
            kwargs[key] = tuple(value) if isinstance(value, list) else value
    return cls(**kwargs)


def load_config(run_dir: Path) -> TrainCfg:
    """The TrainCfg saved in ``run_dir``; a clear error if it is missing or unreadable."""
    path = run_dir / CONFIG_NAME
    if not path.is_file():
        raise CheckpointError(f"{run_dir} is not a clothfling run folder: {CONFIG_NAME} is missing")
    try:
        return _build(TrainCfg, json.loads(path.read_text()))
    except (json.JSONDecodeError, TypeError) as err:
        raise CheckpointError(f"{path} is not a valid config: {err}") from err


def checkpoints(run_dir: Path) -> list[tuple[int, Path]]:
    """All ``model_<it>.pt`` in ``run_dir``, oldest first."""
    found = [(int(m.group(1)), p) for p in run_dir.glob("model_*.pt") if (m := _CKPT.match(p.name))]
    return sorted(found)


def resolve_checkpoint(path: Path) -> tuple[Path, Path]:
    """(run_dir, checkpoint) from a run folder (its latest checkpoint) or a checkpoint file."""
    if path.is_dir():
        found = checkpoints(path)
        if not found:
            raise CheckpointError(f"no model_<iteration>.pt checkpoint in {path}")
        return path, found[-1][1]
    if path.is_file():
        return path.parent, path
    raise CheckpointError(f"checkpoint path {path} does not exist")


def load_checkpoint(path: Path, device: str) -> dict:
    """Load a checkpoint with ``weights_only=True``; corrupt or foreign files give a CheckpointError."""
    try:
        data = torch.load(path, map_location=device, weights_only=True)
    except Exception as err:  # torch raises several types for corrupt files
        raise CheckpointError(f"cannot read checkpoint {path}: {err}") from err
    need = {"actor_state_dict", "critic_state_dict", "optimizer_state_dict", "iter"}
    if not isinstance(data, dict) or not need <= set(data):
        raise CheckpointError(f"{path} is not a clothfling/RSL-RL checkpoint (needs keys {sorted(need)})")
    return data

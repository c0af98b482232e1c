"""Run folders, configs and checkpoints: strict reading, safe loading, one-line errors.

A run folder holds ``config.json`` (the resolved TrainCfg), ``model_<it>.pt`` checkpoints, ``metrics.csv``
and TensorBoard events. Everything here is read as untrusted input (a user points ``eval`` at files they
downloaded): configs are parsed strictly (no missing, unknown, mistyped or non-finite field), checkpoints
are loaded with ``weights_only=True`` (no pickled code runs) and checked against the run's config and
networks. Every failure is a ``CheckpointError`` or ``ConfigError`` whose one-line message names the
file and the field, so the CLI can print it and exit 2. Writes go through ``clothfling.atomic``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import typing
from pathlib import Path
from typing import Any

import torch

from clothfling.atomic import atomic_write_text
from clothfling.config import ConfigError, TrainCfg

_CKPT = re.compile(r"^model_(\d+)\.pt$")
CONFIG_NAME = "config.json"
NEEDED_KEYS = ("actor_state_dict", "critic_state_dict", "optimizer_state_dict", "iter")
RESUMABLE = ("iterations",)
"""TrainCfg fields a resume may change (extending a run); every other field must match the checkpoint's."""
ADDED_FIELDS = (
    "env.observation",
    "env.material",
    "env.robot.model",
    "env.max_time_scale",
    "env.cloth.air",
    "env.limits_speedup",
    "limits_curriculum_start",
    "limits_curriculum_iterations",
    "ppo.final_std",
    "curriculum_front",
    "curriculum_iterations",
)
"""Fields added after runs were saved whose defaults reproduce those runs exactly (the probing
observation, the fixed cloth material, the Panda's limit tables, the air model they flew with, the
learned std, no curriculum):
an older config without them loads with the defaults."""


class CheckpointError(RuntimeError):
    """A missing, corrupt, unsafe or mismatched checkpoint or run folder; the message is one line."""


# -- configs -----------------------------------------------------------------------------------------


def config_json(cfg: TrainCfg) -> str:
    """The canonical JSON text of a config (what ``config.json`` and checkpoints hold)."""
    return json.dumps(dataclasses.asdict(cfg), indent=2, allow_nan=False)


def save_config(run_dir: Path, cfg: TrainCfg) -> None:
    atomic_write_text(run_dir / CONFIG_NAME, config_json(cfg))


def _type_name(hint: Any) -> str:
    return getattr(hint, "__name__", None) or str(hint).replace("typing.", "")


def _coerce(name: str, value: Any, hint: Any) -> Any:
    """``value`` as a value of type ``hint`` (JSON lists become tuples), or a ConfigError naming ``name``.

    Checked by type and not only by the dataclasses' ranges because a string "4" or a bool where a count
    belongs would otherwise surface as an obscure error far from the file, or not at all.
    """
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            raise ConfigError(f"{name} = {value!r} has the wrong type; expected an object ({hint.__name__})")
        return _build(hint, value, f"{name}.")
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"{name} = {value!r} is not allowed; choose one of {', '.join(map(str, args))}")
        return value
    if origin is tuple:
        if not isinstance(value, list):
            raise ConfigError(f"{name} = {value!r} has the wrong type; expected a list ({_type_name(hint)})")
        ellipsis = len(args) == 2 and args[1] is Ellipsis
        if not ellipsis and len(value) != len(args):
            raise ConfigError(f"{name} = {value!r} has {len(value)} items; expected {len(args)}")
        elem = [args[0]] * len(value) if ellipsis else list(args)
        return tuple(_coerce(f"{name}[{i}]", v, h) for i, (v, h) in enumerate(zip(value, elem, strict=True)))
    return _scalar(name, value, hint)


def _scalar(name: str, value: Any, hint: Any) -> Any:
    """A bool, int, float or str field; ints are accepted where floats belong, NaN and inf nowhere."""
    ok = {
        bool: isinstance(value, bool),
        int: isinstance(value, int) and not isinstance(value, bool),
        float: isinstance(value, (int, float)) and not isinstance(value, bool),
        str: isinstance(value, str),
    }.get(hint)
    if ok is None:
        raise ConfigError(f"{name}: unsupported config type {_type_name(hint)}")
    if not ok:
        raise ConfigError(f"{name} = {value!r} has the wrong type; expected {_type_name(hint)}")
    if hint is float:
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{name} = {value!r} is not a finite number; allowed finite reals")
    return value


def _build(cls: type, data: dict, prefix: str = "") -> Any:
    """Rebuild a (nested) config dataclass from ``asdict`` output: every field present, none unknown."""
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ConfigError(
            f"unknown field {prefix}{unknown[0]}; allowed fields of {cls.__name__}: {', '.join(names)}"
        )
    missing = [
        f for f in dataclasses.fields(cls) if f.name not in data and prefix + f.name not in ADDED_FIELDS
    ]
    if missing:
        f = missing[0]
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        shown = default if not dataclasses.is_dataclass(default) else f"{type(default).__name__}()"
        raise ConfigError(
            f"field {prefix}{f.name} is missing; a run's config lists every field "
            f"(from an older clothfling? its default is {shown!r})"
        )
    kwargs = {n: _coerce(f"{prefix}{n}", data[n], hints[n]) for n in names if n in data}
    return cls(**kwargs)


def parse_config(text: str, source: str = "config") -> TrainCfg:
    """A TrainCfg from JSON text; every problem is a ConfigError naming ``source`` and the field."""
    if not text.strip():
        raise ConfigError(f"{source} is empty; expected the run's JSON config")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise ConfigError(
            f"{source} is not valid JSON (line {err.lineno} column {err.colno}: {err.msg})"
        ) from err
    if not isinstance(data, dict):
        raise ConfigError(f"{source} must hold a JSON object (the run's TrainCfg), not {type(data).__name__}")
    try:
        return _build(TrainCfg, data)
    except ConfigError as err:
        raise ConfigError(f"{source}: {err}") from err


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
    """(run_dir, checkpoint) from a run folder (its latest checkpoint) or a checkpoint file."""
    if path.is_dir():
        found = checkpoints(path)
        if not found:
            raise CheckpointError(f"no model_<iteration>.pt checkpoint in {path}")
        return path, found[-1][1]
    if path.is_file():
        return path.parent, path
    raise CheckpointError(f"checkpoint path {path} does not exist")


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


def _check_structure(path: Path, data: Any) -> dict:
    """The checkpoint dict, or a one-line error saying which key or value is wrong."""
    if not isinstance(data, dict) or not set(NEEDED_KEYS) <= set(data):
        raise CheckpointError(
            f"{path} is not a clothfling/RSL-RL checkpoint (needs keys {sorted(NEEDED_KEYS)})"
        )
    for key in ("actor_state_dict", "critic_state_dict"):
        sd = data[key]
        if not isinstance(sd, dict) or not all(torch.is_tensor(v) for v in sd.values()):
            raise CheckpointError(f"{path}: {key} must map parameter names to tensors")
    it = data["iter"]
    if not isinstance(it, int) or isinstance(it, bool) or it < 0:
        raise CheckpointError(f"{path}: iter = {it!r}; allowed an integer >= 0")
    return data


def load_checkpoint(path: Path, device: str, expect: TrainCfg | None = None) -> dict:
    """Load a checkpoint with ``weights_only=True`` and check it; every failure is one CheckpointError.

    ``expect``: the run folder's config; a checkpoint that stored another config is refused, so that
    weights trained on one setup are never evaluated or resumed under another by mistake.
    """
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    if path.stat().st_size == 0:
        raise CheckpointError(f"checkpoint {path} is empty (0 bytes)")
    try:
        data = torch.load(path, map_location=device, weights_only=True)
    except Exception as err:  # torch raises several types for corrupt or unsafe files
        raise _read_error(path, err) from err
    data = _check_structure(path, data)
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
    "CheckpointError",
    "checkpoints",
    "config_difference",
    "config_json",
    "load_checkpoint",
    "load_config",
    "load_weights",
    "parse_config",
    "resolve_checkpoint",
    "save_config",
]

"""Configs as JSON: the canonical text, strict reading, and overrides from a file or the command line.

Torch-free, so the CLI can parse and check a config before any heavy import. Reading is strict (no
missing, unknown, mistyped or non-finite field) and every failure is a ``ConfigError`` naming the
dotted field. An override (``--env.cloth.drag 0``, or a partial JSON via ``--config FILE``) is merged
into the full config's JSON and read back the same strict way, so it is checked like a saved config.
Fields that another field makes moot (``config.cross``) are checked once a config is whole: here for a
saved one, by the CLI for the one it resolves (after its shortcut flags, with the fields it named).
"""

from __future__ import annotations

import dataclasses
import json
import math
import typing
from typing import Any

from clothfling.config.checks import ConfigError
from clothfling.config.cross import check_pairs
from clothfling.config.run import TrainCfg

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
    "env.probe.pause_s",
)
"""Fields added after runs were saved whose defaults reproduce those runs exactly (the probing
observation, the fixed cloth material, the Panda's limit tables, the air model they flew with, the
learned std, no curriculum, the probe without a pause):
an older config without them loads with the defaults."""


def config_json(cfg: TrainCfg) -> str:
    """The canonical JSON text of a config (what ``config.json`` and checkpoints hold)."""
    return json.dumps(dataclasses.asdict(cfg), indent=2, allow_nan=False)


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


def _json_object(text: str, source: str) -> dict:
    """The JSON object in ``text``, or a ConfigError naming ``source`` (empty, invalid, not an object)."""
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
    return data


def _named(source: str, build, *args):
    """``build(*args)`` with ``source`` put in front of any ConfigError's message."""
    try:
        return build(*args)
    except ConfigError as err:
        raise ConfigError(f"{source}: {err}") from err


def parse_config(text: str, source: str = "config") -> TrainCfg:
    """A saved TrainCfg from JSON text; every problem is a ConfigError naming ``source`` and the field.
    A field that another makes moot is a ``config.cross`` warning, never an error: a saved run loads."""
    return check_pairs(_named(source, _build, TrainCfg, _json_object(text, source)))


def _merge(base: dict, over: dict, prefix: str = "") -> dict:
    """``base`` with ``over``'s leaves put in; a key ``base`` lacks is a ConfigError naming its path."""
    out = dict(base)
    for key, value in over.items():
        if key not in base:
            raise ConfigError(f"unknown field {prefix}{key}; allowed: {', '.join(base)}")
        nested = isinstance(base[key], dict) and isinstance(value, dict)
        out[key] = _merge(base[key], value, f"{prefix}{key}.") if nested else value
    return out


def with_overrides(cfg: TrainCfg, over: dict, source: str = "override") -> TrainCfg:
    """``cfg`` with the (nested, partial) ``over`` applied, read back as strictly as a saved config."""
    return _named(source, lambda: _build(TrainCfg, _merge(json.loads(config_json(cfg)), over)))


def config_file(text: str, base: TrainCfg, source: str) -> TrainCfg:
    """A ``--config FILE``: a run's whole config.json (taken as it is, as a saved run is read, so an
    older run's missing fields get the defaults that reproduce it, not ``base``'s), or a partial JSON of
    overrides applied to ``base``."""
    data = _json_object(text, source)
    every = {f.name for f in dataclasses.fields(TrainCfg)}
    added = {name for name in ADDED_FIELDS if "." not in name}  # an older run's config.json lacks these
    whole = every - added <= set(data) <= every
    return _named(source, _build, TrainCfg, data) if whole else with_overrides(base, data, source)

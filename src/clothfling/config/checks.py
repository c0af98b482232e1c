"""Validation helpers shared by every config: a bad value fails where it is made, naming the field."""

from __future__ import annotations

import math


class ConfigError(ValueError):
    """A configuration value outside its allowed range; the message names the field."""


def check_range(
    name: str,
    value: float,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> None:
    """Raise ``ConfigError`` naming ``name`` unless ``lo (<|<=) value (<|<=) hi``."""
    ok = isinstance(value, (int, float)) and math.isfinite(value)
    if ok and lo is not None:
        ok = value > lo if lo_open else value >= lo
    if ok and hi is not None:
        ok = value < hi if hi_open else value <= hi
    if not ok:
        lo_s = "-inf" if lo is None else f"{lo:g}"
        hi_s = "inf" if hi is None else f"{hi:g}"
        left = "(" if lo_open or lo is None else "["
        right = ")" if hi_open or hi is None else "]"
        interval = f"{left}{lo_s}, {hi_s}{right}"
        raise ConfigError(f"{name} = {value!r} is out of range; allowed {interval}")


def check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    """Raise ``ConfigError`` naming ``name`` unless ``value`` is one of ``choices``."""
    if value not in choices:
        raise ConfigError(f"{name} = {value!r} is not allowed; choose one of {', '.join(choices)}")


def check_device(name: str, device: str) -> None:
    """Accept ``cpu``, ``cuda`` or ``cuda:N``."""
    if device in ("cpu", "cuda") or (device.startswith("cuda:") and device[5:].isdigit()):
        return
    raise ConfigError(f"{name} = {device!r} is not a device; allowed cpu, cuda, cuda:N")

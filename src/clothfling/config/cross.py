"""Cross-field checks: a field that another field's value makes meaningless is refused or warned about.

Why: a setting that does nothing reads like a result (``--env.cloth.drag 0.5`` with the air off trains
the very policy it would without it). Each ``Pair`` names a field, the field that can make it moot and
why. A pair fires when the other field makes the field moot and the field was set: named on this
command line (``named``), or away from its default (a saved config, a preset). A named field of a
``refuse`` pair is a ConfigError (a knob of a feature that is off); anything else that fires is a
``ConfigWarning`` (a physics choice a sweep may share across runs, or a saved run, which must load).
Checked where a config is whole: ``config.io.parse_config`` (saved runs) and the CLI's resolution. The
defaults never fire: every preset and committed config.json loads silently (tests/config).
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from collections.abc import Callable, Collection, Iterable
from dataclasses import dataclass
from typing import Any

from clothfling.config.checks import ConfigError
from clothfling.config.material import MaterialRanges
from clothfling.config.run import TrainCfg


class ConfigWarning(UserWarning):
    """A config field that another field makes meaningless; the run goes on."""


@dataclass(frozen=True)
class Pair:
    """``field`` (dotted, from TrainCfg) has no effect while ``moot(value of other)`` holds."""

    field: str
    other: str
    moot: Callable[[Any], bool]
    why: str
    refuse: bool = True


def _each(names: Iterable[str], other: str, moot: Callable[[Any], bool], why: str, refuse: bool = True):
    return tuple(Pair(name, other, moot, why, refuse) for name in names)


def _off(value: float) -> bool:
    return value == 0.0


XPBD_ONLY = (
    *(f"env.sim.{name}" for name in ("xpbd_kernel", "cpu_impl", "substeps", "iterations", "stretch_passes")),
    *(f"env.sim.{name}" for name in ("xpbd_shortcuts", "aero_every", "cpu_threads")),
    *(f"env.cloth.self_contact_{name}" for name in ("margin", "pairs")),
)
"""What only the xpbd backend reads (VBD steps ``vbd_substeps`` x ``vbd_iterations`` in Newton's solver,
with Newton's own contact search, and its air every substep)."""
VBD_ONLY = tuple(f"env.sim.vbd_{name}" for name in ("material", "iterations", "substeps", "contact_ke"))
AIR_ONLY = ("env.cloth.drag", "env.cloth.lift", "env.cloth.air_density", "env.sim.aero_every")
LIMITS_ONLY = ("env.limits_speedup", "env.max_time_scale", "limits_curriculum_start")
RANGES = tuple(f"env.material.ranges.{f.name}" for f in dataclasses.fields(MaterialRanges))

PAIRS: tuple[Pair, ...] = (
    *_each(XPBD_ONLY, "env.sim.backend", "vbd".__eq__, "VBD runs Newton's solver on its vbd_* settings"),
    *_each(VBD_ONLY, "env.sim.backend", "xpbd".__eq__, "only the vbd backend reads the vbd_* settings"),
    Pair("env.sim.cpu_impl", "env.sim.xpbd_kernel", "block".__eq__, "the block kernel is Warp's anywhere"),
    Pair("env.sim.cpu_impl", "env.sim.device", lambda d: d != "cpu", "CUDA always runs Warp's kernels"),
    *_each(AIR_ONLY, "env.cloth.air", "off".__eq__, "no aerodynamic force is computed", refuse=False),
    *_each(LIMITS_ONLY, "env.limits", "off".__eq__, "placements run as commanded", refuse=False),
    *_each(RANGES, "env.material.mode", "fixed".__eq__, "every cloth has env.cloth's material", refuse=False),
    Pair("env.resample_every", "env.probe_mode", "once".__eq__, "the cloths are drawn once"),
    Pair("curriculum_iterations", "curriculum_front", _off, "the reach curriculum is off"),
    Pair("limits_curriculum_iterations", "limits_curriculum_start", _off, "the limits curriculum is off"),
    Pair("ppo.desired_kl", "ppo.schedule", "adaptive".__ne__, "only the adaptive schedule targets a KL"),
)
"""Every field another can make meaningless, read off the code that uses them. Not here: ``probe.*``
under static-start (the probe still runs, and export sends it to the robot), ``cloth.self_contact_*``
with self-contact off (the pair buffers are still sized and searched), ``settle_s`` without release."""


def _get(cfg: TrainCfg, dotted: str) -> Any:
    return functools.reduce(getattr, dotted.split("."), cfg)


def _default(cfg: TrainCfg, dotted: str) -> Any:
    """The declared default of field ``dotted`` (in the dataclass that holds it)."""
    *path, name = dotted.split(".")
    holder = _get(cfg, ".".join(path)) if path else cfg
    f = next(f for f in dataclasses.fields(holder) if f.name == name)
    return f.default if f.default is not dataclasses.MISSING else f.default_factory()


def named_fields(tree: dict, prefix: str = "") -> frozenset[str]:
    """The dotted leaves of a nested override (``{"env": {"seed": 1}}`` -> ``{"env.seed"}``)."""
    out: set[str] = set()
    for key, value in tree.items():
        out |= named_fields(value, f"{prefix}{key}.") if isinstance(value, dict) else {prefix + key}
    return frozenset(out)


def moot_pairs(cfg: TrainCfg, named: Collection[str] = ()) -> list[tuple[Pair, bool]]:
    """(pair, whether its field was named) of every pair that fires on ``cfg``."""
    fired = []
    for pair in PAIRS:
        was_named = pair.field in named
        if pair.moot(_get(cfg, pair.other)) and (
            was_named or _get(cfg, pair.field) != _default(cfg, pair.field)
        ):
            fired.append((pair, was_named))
    return fired


def message(cfg: TrainCfg, pair: Pair) -> str:
    """One line naming both fields, their values and why the first does nothing."""
    field, other = (f"{name} = {_get(cfg, name)!r}" for name in (pair.field, pair.other))
    return f"{field} has no effect with {other} ({pair.why})"


def check_pairs(cfg: TrainCfg, named: Collection[str] = ()) -> TrainCfg:
    """``cfg`` once no refused pair fires; the first refused is a ConfigError, each other a ConfigWarning
    (once per message under Python's default filter; the CLI prints it as one line)."""
    fired = moot_pairs(cfg, named)
    for pair, was_named in fired:
        if was_named and pair.refuse:
            raise ConfigError(f"{message(cfg, pair)}; drop {pair.field} or change {pair.other}")
    for pair, _ in fired:
        warnings.warn(message(cfg, pair), ConfigWarning, stacklevel=1)  # one place: once per message
    return cfg

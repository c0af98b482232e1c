"""Named presets: values of the config dataclasses, never copies of code.

``ci`` runs in seconds for tests, ``quick`` fits a 2-core laptop, ``paper`` is the paper's setup.
"""

from __future__ import annotations

from dataclasses import replace

from clothfling.config import ConfigError, EnvCfg, SimCfg

PRESETS: tuple[str, ...] = ("ci", "quick", "paper")


def env_preset(name: str) -> EnvCfg:
    """The FlingEnv config of preset ``name``."""
    if name == "ci":
        return EnvCfg(num_envs=4, sim=SimCfg(substeps=8))
    if name == "quick":
        return EnvCfg(num_envs=32)
    if name == "paper":
        return EnvCfg(num_envs=64)
    raise ConfigError(f"preset = {name!r} is not allowed; choose one of {', '.join(PRESETS)}")


def with_method(cfg: EnvCfg, method: str) -> EnvCfg:
    """The same env config for a baseline: ``full``, ``static-start`` or ``single-length``."""
    return replace(cfg, method=method)

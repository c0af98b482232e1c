"""Typed configuration for every layer, with units, and validation that names the field.

Each dataclass checks itself in ``__post_init__`` so that a bad value fails where it is made (the CLI,
a preset, a test), with the field name and the allowed range, instead of deep inside a kernel.
Presets (``clothfling.presets``) are values of these classes, not copies of code. One module per
concern: ``sim`` (cloth, integrator), ``material`` (per-env materials), ``motion`` (robot, DMP,
probing), ``task`` (rewards, coverage, env) and ``run`` (PPO, training, evaluation), plus ``cross``
(a field that another makes meaningless, checked where a config is read); everything is importable
from here.
"""

from clothfling.config.checks import ConfigError, check_choice, check_device, check_range
from clothfling.config.cross import ConfigWarning, check_pairs
from clothfling.config.material import MATERIAL_FIELDS, MaterialCfg, MaterialRanges
from clothfling.config.motion import DmpCfg, ProbeCfg, RobotCfg
from clothfling.config.run import EvalCfg, PpoCfg, TrainCfg
from clothfling.config.sim import ClothCfg, SimCfg
from clothfling.config.task import (
    ABLATION_NOTES,
    ABLATIONS,
    METHOD_REGISTRY,
    METHODS,
    CoverageCfg,
    EnvCfg,
    Method,
    RewardCfg,
    ablation_of,
    with_ablation,
)

__all__ = [
    "ABLATION_NOTES",
    "ABLATIONS",
    "MATERIAL_FIELDS",
    "METHOD_REGISTRY",
    "METHODS",
    "ClothCfg",
    "ConfigError",
    "ConfigWarning",
    "CoverageCfg",
    "DmpCfg",
    "EnvCfg",
    "EvalCfg",
    "MaterialCfg",
    "MaterialRanges",
    "Method",
    "PpoCfg",
    "ProbeCfg",
    "RewardCfg",
    "RobotCfg",
    "SimCfg",
    "TrainCfg",
    "ablation_of",
    "check_choice",
    "check_device",
    "check_pairs",
    "check_range",
    "with_ablation",
]

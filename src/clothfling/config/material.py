"""Per-env cloth materials: fixed (every env the ``ClothCfg``'s material) or randomised per env.

``MaterialRanges`` spans the named materials of ``sim.materials`` (silk 0.06 to towel 0.45 kg/m^2),
so that a policy trained on randomised cloths has seen every named one; ``sim.materials`` documents
where the values come from. The drawn fields are the ones the cloth kernels take per env: the areal
density (particle masses), shear and bend compliance, velocity damping and ground friction. Stretch
compliance, thickness, self-friction and the air model stay batch-wide ``ClothCfg`` scalars: the
stretch is near-rigid for every cloth, and thickness sets the contact pair search's reach.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Literal

from clothfling.config.checks import check_choice, check_range
from clothfling.config.sim import ClothCfg

MATERIAL_FIELDS: tuple[str, ...] = (
    "areal_density",
    "shear_compliance",
    "bend_compliance",
    "damping",
    "friction",
)
"""``ClothCfg`` fields that may differ between the envs of one batch."""


@dataclass(frozen=True)
class MaterialRanges:
    """Uniform randomisation ranges (lo, hi) of the per-env material fields; log-uniform for compliances."""

    areal_density: tuple[float, float] = (0.06, 0.45)
    """[kg/m^2]: silk (0.06) to towel (0.45) around cotton (0.2)."""
    shear_compliance: tuple[float, float] = (2e-3, 1e-2)
    """[m/N], log-uniform: towel (2e-3) to silk (1e-2)."""
    bend_compliance: tuple[float, float] = (0.2, 5.0)
    """[m/N], log-uniform: towel (0.2) to silk (5); paper-physx's 2e-3 is left out (it springs back)."""
    damping: tuple[float, float] = (0.1, 0.4)
    """[1/s]: silk (0.1) to towel (0.4)."""
    friction: tuple[float, float] = (0.3, 0.6)
    """Coulomb coefficient against the table: silk (0.3) to towel (0.6)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            lo, hi = getattr(self, f.name)
            check_range(f"material_ranges.{f.name}[0]", lo, 0.0, None)
            check_range(f"material_ranges.{f.name}[1]", hi, lo, None)
            ClothCfg(**{f.name: lo})  # both ends must be valid ClothCfg values
            ClothCfg(**{f.name: hi})
        for name in ("shear_compliance", "bend_compliance"):
            check_range(f"material_ranges.{name}[0]", getattr(self, name)[0], 0.0, None, lo_open=True)


MaterialMode = Literal["fixed", "random", "single"]
MATERIAL_MODES: tuple[str, ...] = ("fixed", "random", "single")


@dataclass(frozen=True)
class MaterialCfg:
    """How ``FlingEnv`` gives its envs their materials."""

    mode: MaterialMode = "fixed"
    """fixed: every env has ``EnvCfg.cloth``'s material (cotton by default; a named one through
    ``sim.materials.material``), in training and evaluation: the paper's setup. random: each env
    draws its own from ``ranges`` (seeded by ``EnvCfg.seed``) at construction and at every probe
    resample; the eval cloths draw theirs from ``EvalCfg.seed``. single: trains on ``cloth``'s material
    but is evaluated on random ones, the single-material ablation (the analogue of single-length)."""
    ranges: MaterialRanges = field(default_factory=MaterialRanges)
    """Ranges of ``mode = "random"``."""

    def __post_init__(self) -> None:
        check_choice("env.material.mode", self.mode, MATERIAL_MODES)

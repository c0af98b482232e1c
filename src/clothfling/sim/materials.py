"""Named cloth materials as ``ClothCfg`` values, and ranges for randomising them.

Mapping from the paper's Isaac Sim (PhysX PBD particle cloth) settings
----------------------------------------------------------------------
The paper sets stretch 1e6, shear 200, bend 500 and spring damping 0.2. PhysX particle cloth solves
its springs as XPBD constraints whose compliance is the inverse spring stiffness, in stage units
(Isaac Lab uses metres and kilograms), so ``compliance = 1 / k`` [m/N] per constraint:

==============  ============  =====================  ===========================================
PhysX setting   value         our field              value
==============  ============  =====================  ===========================================
stretch         1e6 N/m       stretch_compliance     1e-6 m/N (taken as is: rigid at our steps)
shear           200 N/m       shear_compliance       5e-3 m/N (taken as is)
bend            500 N/m       bend_compliance        2e-3 m/N only in ``paper-physx``; see below
spring damping  0.2           damping                0.2 1/s velocity damping (approximation)
==============  ============  =====================  ===========================================

Caveats, measured or argued:

- Spring stiffnesses depend on the mesh resolution, which the paper does not give; we take them per
  constraint at our ~3.5 cm spacing.
- **Bend.** A skip-one distance spring of k = 500 N/m stores ~2 J when a fold closes it by 7 cm: more
  than the whole cloth's potential energy (0.1 kg x 9.81 x 0.5 m ~ 0.5 J). Measured here, a cloth
  dropped onto the ground with it sprang back up to 0.5 m. Real cotton's flexural rigidity is
  ~1e-5 N m (Kawabata B ~ 0.1 gf cm^2/cm), a bending length (B / (density g))^(1/3) of ~1.7 cm,
  below our spacing: bending hardly resists at this resolution. Matching B at a 90-degree fold of a
  skip-one spring gives k ~ 7 B / h^2 ~ 0.06 N/m; we use 1 N/m (compliance 1 m/N), which keeps a
  faint resistance that damps grid-scale crumpling and settles flat. ``paper-physx`` keeps 2e-3.
- **Damping.** PhysX's spring damping acts on the relative velocity along each spring; ours is a
  uniform velocity decay of 0.2 1/s plus the air drag, which dominates in flight.

Friction: cloth on a table is ~0.3-0.6, so cotton uses 0.5 (not the 0.8+ of many cloth demos).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import torch

from clothfling.config import ClothCfg, ConfigError, check_range


def physx_to_compliance(stiffness: float) -> float:
    """XPBD compliance [m/N] of a PhysX PBD spring of ``stiffness`` [N/m] (inverse stiffness)."""
    check_range("stiffness", stiffness, 0.0, None, lo_open=True)
    return 1.0 / stiffness


COTTON = ClothCfg()
"""Light cotton sheet: 0.2 kg/m^2, the default (terminal velocity ~1.65 m/s falling flat)."""

TOWEL = replace(
    COTTON,
    areal_density=0.45,
    shear_compliance=2e-3,
    bend_compliance=0.2,
    damping=0.4,
    thickness=0.006,
    friction=0.6,
)
"""Thin terry towel: heavier, stiffer in shear and bending, grippier on the table."""

SILK = replace(
    COTTON,
    areal_density=0.06,
    shear_compliance=1e-2,
    bend_compliance=5.0,
    damping=0.1,
    thickness=0.002,
    friction=0.3,
)
"""Silk-like: very light (air-dominated, terminal velocity ~0.9 m/s), limp, slippery."""

PAPER_PHYSX = replace(
    COTTON,
    stretch_compliance=physx_to_compliance(1e6),
    shear_compliance=physx_to_compliance(200.0),
    bend_compliance=physx_to_compliance(500.0),
)
"""The paper's PhysX springs taken literally (stiff skip-one bending: see the module docstring)."""

MATERIALS: dict[str, ClothCfg] = {
    "cotton": COTTON,
    "towel": TOWEL,
    "silk": SILK,
    "paper-physx": PAPER_PHYSX,
}


def material(name: str, **overrides) -> ClothCfg:
    """The ``ClothCfg`` of material ``name`` with optional field overrides (e.g. ``width``)."""
    if name not in MATERIALS:
        raise ConfigError(f"material = {name!r} is not allowed; choose one of {', '.join(MATERIALS)}")
    return replace(MATERIALS[name], **overrides)


@dataclass(frozen=True)
class MaterialRanges:
    """Uniform randomisation ranges (lo, hi) of material fields; log-uniform for compliances."""

    areal_density: tuple[float, float] = (0.1, 0.45)
    """[kg/m^2]: silk-to-towel span around cotton."""
    shear_compliance: tuple[float, float] = (2e-3, 1e-2)
    """[m/N], log-uniform."""
    bend_compliance: tuple[float, float] = (0.2, 5.0)
    """[m/N], log-uniform."""
    damping: tuple[float, float] = (0.1, 0.4)
    """[1/s]."""
    friction: tuple[float, float] = (0.3, 0.6)
    """Coulomb coefficient against the table."""

    def __post_init__(self) -> None:
        for f in fields(self):
            lo, hi = getattr(self, f.name)
            check_range(f"material_ranges.{f.name}[0]", lo, 0.0, None)
            check_range(f"material_ranges.{f.name}[1]", hi, lo, None)
            ClothCfg(**{f.name: lo})  # both ends must be valid ClothCfg values
            ClothCfg(**{f.name: hi})

    def sample(self, base: ClothCfg, generator: torch.Generator) -> ClothCfg:
        """One material drawn from the ranges, other fields from ``base``."""
        out = {}
        for f in fields(self):
            lo, hi = getattr(self, f.name)
            u = float(torch.rand((), generator=generator))
            if f.name.endswith("compliance") and lo > 0:
                out[f.name] = lo * (hi / lo) ** u
            else:
                out[f.name] = lo + (hi - lo) * u
        return replace(base, **out)

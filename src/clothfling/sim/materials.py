"""Named cloth materials as ``ClothCfg`` values, and per-env materials drawn from ``MaterialRanges``.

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

from dataclasses import dataclass, replace

import torch

from clothfling.config import ClothCfg, ConfigError, check_range
from clothfling.config.material import MATERIAL_FIELDS, MaterialRanges
from clothfling.sim.formulas import alpha_tilde, velocity_decay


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


@dataclass
class EnvMaterials:
    """Per-env material fields (``config.material.MATERIAL_FIELDS``), float64 on the CPU.

    The cloth backends take one of these at construction and ``reshape``; they turn it into their
    per-env kernel arrays (masses, alpha-tildes, decay, friction), so no kernel recompiles per material.
    """

    areal_density: torch.Tensor  # (E,) [kg/m^2]
    shear_compliance: torch.Tensor  # (E,) [m/N]
    bend_compliance: torch.Tensor  # (E,) [m/N]
    damping: torch.Tensor  # (E,) [1/s]
    friction: torch.Tensor  # (E,) Coulomb coefficient against the ground

    @classmethod
    def fixed(cls, cloth: ClothCfg, n: int) -> EnvMaterials:
        """``n`` envs all of ``cloth``'s material."""
        full = {k: torch.full((n,), float(getattr(cloth, k)), dtype=torch.float64) for k in MATERIAL_FIELDS}
        return cls(**full)

    def __len__(self) -> int:
        return int(self.areal_density.shape[0])

    def where(self, mask: torch.Tensor, other: EnvMaterials) -> EnvMaterials:
        """``other``'s material in the envs where ``mask`` (E,) is True, this one's elsewhere."""
        m = mask.detach().bool().cpu()
        out = {k: torch.where(m, getattr(other, k), getattr(self, k)) for k in MATERIAL_FIELDS}
        return EnvMaterials(**out)

    def of(self, base: ClothCfg, e: int) -> ClothCfg:
        """``base`` with env ``e``'s material fields (validated by ``ClothCfg``)."""
        return replace(base, **{k: float(getattr(self, k)[e]) for k in MATERIAL_FIELDS})

    def table(self) -> torch.Tensor:
        """(E, 5) float64, columns in ``MATERIAL_FIELDS`` order."""
        return torch.stack([getattr(self, k) for k in MATERIAL_FIELDS], 1)

    def check(self, base: ClothCfg, n: int) -> None:
        """Raise ``ConfigError`` unless there are ``n`` envs and every value is a valid ``ClothCfg`` one."""
        for k in MATERIAL_FIELDS:
            shape = tuple(getattr(self, k).shape)
            if shape != (n,):
                raise ConfigError(f"materials.{k} must have shape ({n},), got {shape}")
        lo = EnvMaterials(**{k: getattr(self, k).min().reshape(1) for k in MATERIAL_FIELDS})
        hi = EnvMaterials(**{k: getattr(self, k).max().reshape(1) for k in MATERIAL_FIELDS})
        lo.of(base, 0)
        hi.of(base, 0)


def material_span(cloth: ClothCfg, ranges: MaterialRanges | None = None) -> EnvMaterials:
    """(2,) the lowest and highest value per field of ``cloth``'s material, with ``ranges`` if given:
    the materials a batch may hold, from which the solver's batch-wide choices are made (so they never
    depend on the batch itself, ``sim.xpbd.shortcuts.span_shortcuts``)."""
    out = {}
    for k in MATERIAL_FIELDS:
        c = float(getattr(cloth, k))
        lo, hi = getattr(ranges, k) if ranges is not None else (c, c)
        out[k] = torch.tensor([min(lo, c), max(hi, c)], dtype=torch.float64)
    return EnvMaterials(**out)


def draw_materials(ranges: MaterialRanges, n: int, generator: torch.Generator) -> EnvMaterials:
    """``n`` materials drawn independently per field from ``ranges`` (log-uniform compliances)."""
    u = torch.rand(n, len(MATERIAL_FIELDS), generator=generator, dtype=torch.float64)  # (n, 5)
    out = {}
    for j, k in enumerate(MATERIAL_FIELDS):
        lo, hi = getattr(ranges, k)
        out[k] = lo * (hi / lo) ** u[:, j] if k.endswith("compliance") else lo + (hi - lo) * u[:, j]
    return EnvMaterials(**out)


KERNEL_FIELDS: tuple[str, ...] = ("a_shear", "a_bend", "decay", "mu")
"""Columns of the per-env kernel material array: alpha-tilde of shear and bend (compliance / dt^2 of a
substep), the substep's velocity decay exp(-damping dt) and the ground friction."""


def kernel_table(mats: EnvMaterials, dt: float) -> tuple[torch.Tensor, torch.Tensor]:
    """(E, 4) float32 kernel materials (``KERNEL_FIELDS``) for substep ``dt`` [s], and the (E,) float64
    bend alpha-tildes (for ``xpbd.shortcuts.xpbd_shortcuts``).

    Computed per env in Python floats, then rounded once to float32: the same values a scalar kernel
    argument of the same material had, so a fixed material steps bitwise as before.
    """
    shear, bend = mats.shear_compliance.tolist(), mats.bend_compliance.tolist()
    damping, mu = mats.damping.tolist(), mats.friction.tolist()
    per_env = zip(shear, bend, damping, mu, strict=True)
    rows = [[alpha_tilde(s, dt), alpha_tilde(b, dt), velocity_decay(d, dt), m] for s, b, d, m in per_env]
    a_bend = torch.tensor([alpha_tilde(b, dt) for b in bend], dtype=torch.float64)
    return torch.tensor(rows, dtype=torch.float32), a_bend

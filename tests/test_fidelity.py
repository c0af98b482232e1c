"""Fidelity of the XPBD cloth: air drag against the analytic drag balance, materials (CPU, small scenes)."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch

from clothfling.config import ClothCfg, ConfigError, SimCfg
from clothfling.sim.cloth import XpbdCloth, flat_positions
from clothfling.sim.materials import MATERIALS, MaterialRanges, material, physx_to_compliance

G = 9.81
SIM = SimCfg()


def grasp(e: int) -> torch.Tensor:
    """(E, 2, 3) [m] grasp points W apart along y at 1 m (unused once released)."""
    g = torch.zeros(e, 2, 3)
    g[:, 0, 1], g[:, 1, 1], g[:, :, 2] = -0.35, 0.35, 1.0
    return g


def dropped(cfg: ClothCfg, length: float, z: float) -> XpbdCloth:
    """One released cloth laid flat at height z [m], at rest."""
    lengths = torch.tensor([length])
    c = XpbdCloth(cfg, SIM, lengths, grasp(1))
    s = c.snapshot()
    s.positions = flat_positions(c.rows, c.cols, c.n_max, cfg.width, lengths, z)
    s.grasped[:] = False
    c.restore(s, torch.tensor([True]))
    return c


def run(c: XpbdCloth, frames: int) -> None:
    for _ in range(frames):
        c.step(grasp(c.num_envs))


def terminal_velocity(cfg: ClothCfg) -> float:
    """Flat plate falling flat: density g = rho C_d v^2 / 2 per unit area [m/s]."""
    return math.sqrt(2 * cfg.areal_density * G / (cfg.air_density * cfg.drag))


@pytest.mark.parametrize("name", ["cotton", "silk"])
def test_terminal_velocity_of_a_flat_sheet(name):
    cfg = replace(material(name), self_contact=False)
    c = dropped(cfg, 0.5, 3.0)
    run(c, 120)  # 1 s >> the drag time constant v_t / g ~ 0.1-0.17 s
    vz = c.velocities()[..., 2][c.active_mask()]
    v_t = terminal_velocity(cfg)
    assert abs(-float(vz.mean()) / v_t - 1) < 0.15
    assert float(c.positions()[..., 2][c.active_mask()].min()) > 1.0  # still in the air


def time_to_land(cfg: ClothCfg, z0: float) -> tuple[float, XpbdCloth]:
    """[s] until the sheet's mean height is within 1 mm of the ground, and the cloth after 1.5 s."""
    c = dropped(cfg, 0.6, z0)
    landed = None
    for k in range(180):
        c.step(grasp(1))
        z = c.positions()[..., 2][c.active_mask()]
        if landed is None and float(z.mean()) < cfg.thickness + 1e-3:
            landed = (k + 1) * SIM.frame_dt
    assert landed is not None
    return landed, c


def test_flat_drop_with_air_is_slower_than_free_fall_and_lands_flat():
    cfg = replace(ClothCfg(), self_contact=False)
    t_air, c = time_to_land(cfg, 0.5)
    t_vacuum, _ = time_to_land(replace(cfg, air_density=0.0), 0.5)
    t_free = math.sqrt(2 * (0.5 - cfg.thickness) / G)  # 0.318 s
    assert t_vacuum == pytest.approx(t_free, abs=2 * SIM.frame_dt)
    assert t_air > 1.3 * t_free  # drag-limited: ~0.5 m / 1.65 m/s plus the speed-up phase
    z = c.positions()[..., 2][c.active_mask()]
    assert abs(float(z.mean()) - cfg.thickness) < 5e-4 and float(z.max()) < cfg.thickness + 2e-3


def test_materials_are_valid_distinct_and_mapped():
    assert set(MATERIALS) >= {"cotton", "towel", "silk"}
    assert MATERIALS["cotton"] == ClothCfg()
    dens = [MATERIALS[n].areal_density for n in ("silk", "cotton", "towel")]
    assert dens == sorted(dens) and len(set(dens)) == 3
    assert all(0.3 <= m.friction <= 0.6 for m in MATERIALS.values())
    paper = MATERIALS["paper-physx"]
    assert paper.stretch_compliance == pytest.approx(1e-6) and paper.bend_compliance == pytest.approx(2e-3)
    assert physx_to_compliance(200.0) == pytest.approx(5e-3)
    assert material("towel", width=0.5).width == 0.5
    with pytest.raises(ConfigError, match="material"):
        material("denim")


def test_material_ranges_sample_inside_and_validate():
    r = MaterialRanges()
    gen = torch.Generator().manual_seed(0)
    draws = [r.sample(ClothCfg(), gen) for _ in range(50)]
    for name in ("areal_density", "bend_compliance", "friction"):
        lo, hi = getattr(r, name)
        vals = [getattr(d, name) for d in draws]
        assert lo <= min(vals) and max(vals) <= hi and max(vals) - min(vals) > 0.5 * (hi - lo) * 0.5
    with pytest.raises(ConfigError, match="material_ranges.friction"):
        MaterialRanges(friction=(0.6, 0.3))
    with pytest.raises(ConfigError, match="cloth.friction"):
        MaterialRanges(friction=(0.3, 3.0))

"""Per-env materials: the ranges, the draws, that they reach every backend's kernels, and the physics
they should change (a heavy and a light cloth fall alike in vacuum; in air the heavy one falls faster)."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch

from clothfling.config import MATERIAL_FIELDS, ClothCfg, ConfigError, MaterialRanges, SimCfg
from clothfling.sim import make_cloth
from clothfling.sim.base import flat_positions
from clothfling.sim.materials import MATERIALS, PAPER_PHYSX, EnvMaterials, draw_materials, kernel_table

SIM = SimCfg()
DT = SIM.frame_dt / SIM.substeps


def grasp(e: int, z: float = 1.0) -> torch.Tensor:
    g = torch.zeros(e, 2, 3)
    g[:, 0, 1], g[:, 1, 1], g[:, :, 2] = -0.35, 0.35, z
    return g


def two(light: float = 0.06, heavy: float = 0.45) -> EnvMaterials:
    """Cotton in both envs but for the areal density [kg/m^2]: env 0 light, env 1 heavy."""
    m = EnvMaterials.fixed(ClothCfg(), 2)
    m.areal_density = torch.tensor([light, heavy], dtype=torch.float64)
    return m


def test_ranges_span_every_named_material_but_paper_physx():
    r = MaterialRanges()
    for name, cfg in MATERIALS.items():
        inside = all(getattr(r, k)[0] <= getattr(cfg, k) <= getattr(r, k)[1] for k in MATERIAL_FIELDS)
        assert inside == (cfg is not PAPER_PHYSX), name
    with pytest.raises(ConfigError, match="material_ranges.friction"):
        MaterialRanges(friction=(0.6, 0.3))
    with pytest.raises(ConfigError, match="cloth.areal_density"):
        MaterialRanges(areal_density=(0.0, 0.3))


def test_draws_are_seeded_inside_and_spread():
    r = MaterialRanges()
    a = draw_materials(r, 200, torch.Generator().manual_seed(3))
    b = draw_materials(r, 200, torch.Generator().manual_seed(3))
    assert torch.equal(a.table(), b.table())
    for k in MATERIAL_FIELDS:
        lo, hi = getattr(r, k)
        v = getattr(a, k)
        assert lo <= float(v.min()) and float(v.max()) <= hi and float(v.max() - v.min()) > 0.8 * (hi - lo)
    # log-uniform compliances: the geometric midpoint splits the draws about in half
    mid = math.sqrt(r.bend_compliance[0] * r.bend_compliance[1])
    assert 0.4 < float((a.bend_compliance < mid).double().mean()) < 0.6


@pytest.mark.parametrize("kind", ["numba", "warp", "block"])
def test_drawn_materials_reach_the_xpbd_kernels(kind):
    sim = {"numba": SIM, "warp": replace(SIM, cpu_impl="warp"), "block": replace(SIM, xpbd_kernel="block")}[
        kind
    ]
    lengths = torch.tensor([0.5, 0.6, 0.7])
    mats = draw_materials(MaterialRanges(), 3, torch.Generator().manual_seed(1))
    c = make_cloth(ClothCfg(), sim, lengths, grasp(3), mats)
    table, _ = kernel_table(mats, DT)
    assert torch.equal(c._t["mat"], table)  # (E, 4): what the frame kernel reads per env
    total = c.masses().sum(1).double()
    assert torch.allclose(total, mats.areal_density * 0.7 * lengths.double(), rtol=1e-5)
    c.step(grasp(3))
    if kind == "numba":  # the block's lanes hold each env's material after the load
        assert torch.equal(torch.from_numpy(c._lanes[5][0][:, :3]).T, table)
    # a reshape with new materials rebuilds the masses and the table of the masked envs only
    new = EnvMaterials.fixed(MATERIALS["towel"], 3)
    mask = torch.tensor([False, True, False])
    c.reshape(mask, lengths, grasp(3), new)
    assert torch.equal(c._t["mat"][1], kernel_table(new, DT)[0][1]) and torch.equal(c._t["mat"][0], table[0])
    assert float(c.masses()[1].sum()) == pytest.approx(0.45 * 0.7 * 0.6, rel=1e-5)


def test_drawn_materials_reach_vbd():
    lengths = torch.tensor([0.5, 0.5])
    mats = two()
    mats.damping = torch.tensor([0.1, 0.4], dtype=torch.float64)
    mats.bend_compliance = torch.tensor([0.2, 5.0], dtype=torch.float64)
    c = make_cloth(ClothCfg(), replace(SIM, backend="vbd"), lengths, grasp(2), mats)
    mass = torch.from_numpy(c._mass0).view(2, -1).sum(1).double()
    assert torch.allclose(mass, mats.areal_density * 0.7 * 0.5, rtol=1e-5)
    decay = torch.from_numpy(c._decay.numpy()).view(2, -1)[:, 0].double()
    dt = SIM.frame_dt / c.substeps
    assert torch.allclose(decay, torch.exp(-mats.damping * dt), rtol=1e-6)
    ke = torch.from_numpy(c._model.spring_stiffness.numpy()).view(2, -1)  # (E, springs) [N/m]
    assert ke.amin(1).tolist() == pytest.approx(
        [1 / 0.2, 1 / 5.0], rel=1e-6
    )  # the bend springs, 1 / compliance


def fall(air: float, kind: str = "numba", seconds: float = 0.4) -> torch.Tensor:
    """(2,) [m] mean drop of a light and a heavy cloth released flat from 2 m, air density ``air``."""
    cfg = ClothCfg(air_density=air, self_contact=False)
    sim = SIM if kind == "numba" else replace(SIM, cpu_impl="warp")
    lengths = torch.tensor([0.5, 0.5])
    c = make_cloth(cfg, sim, lengths, grasp(2, 2.0), two())
    s = c.snapshot()
    s.positions = flat_positions(c.rows, c.cols, c.n_max, cfg.width, lengths, 2.0)
    s.grasped[:] = False
    c.restore(s, torch.ones(2, dtype=torch.bool))
    z0 = c.positions()[..., 2].clone()
    for _ in range(round(seconds / SIM.frame_dt)):
        c.step(grasp(2, 2.0))
    act = c.active_mask()
    return torch.stack([(z0 - c.positions()[..., 2])[e][act[e]].mean() for e in range(2)])


def test_in_vacuum_a_heavy_and_a_light_cloth_fall_alike():
    drop = fall(air=0.0)
    t = 0.4
    ideal = 0.5 * 9.81 * t * t * (1 - 0.2 * t / 3)  # damping 0.2 1/s: v = g (1 - exp(-c t)) / c, to O(c t)
    assert float((drop - ideal).abs().max()) < 0.01 * ideal
    assert float((drop[0] - drop[1]).abs()) < 1e-5  # mass cancels without air


def test_in_air_the_heavy_cloth_falls_faster():
    drop = fall(air=1.2)
    # a flat plate's terminal speed sqrt(2 density g / (rho C_d)): 0.9 m/s at 0.06, 2.4 m/s at 0.45 kg/m^2
    assert float(drop[1]) > 1.5 * float(drop[0])
    assert torch.equal(drop, fall(air=1.2, kind="warp"))  # and both CPU paths agree bitwise

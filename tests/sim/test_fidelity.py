"""Fidelity of the XPBD cloth: air drag against the analytic drag balance, materials (CPU, small scenes).

The checks that take ``xpbd_cls`` run on Warp's kernels and again on the numba CPU path.
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch

from clothfling.config import ClothCfg, ConfigError, SimCfg
from clothfling.sim.base import flat_positions, grid_triangles
from clothfling.sim.materials import MATERIALS, material, physx_to_compliance
from clothfling.sim.xpbd.warp.backend import XpbdCloth
from support.cloth import grasp, z_folded

G = 9.81
SIM = SimCfg()


def dropped(cfg: ClothCfg, length: float, z: float, cls: type) -> XpbdCloth:
    """One released cloth of backend ``cls`` laid flat at height z [m], at rest."""
    lengths = torch.tensor([length])
    c = cls(cfg, SIM, lengths, grasp(1))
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
def test_terminal_velocity_of_a_flat_sheet(name, xpbd_cls):
    cfg = replace(material(name), self_contact=False)
    c = dropped(cfg, 0.5, 3.0, xpbd_cls)
    run(c, 120)  # 1 s >> the drag time constant v_t / g ~ 0.1-0.17 s
    vz = c.velocities()[..., 2][c.active_mask()]
    v_t = terminal_velocity(cfg)
    assert abs(-float(vz.mean()) / v_t - 1) < 0.15
    assert float(c.positions()[..., 2][c.active_mask()].min()) > 1.0  # still in the air


def time_to_land(cfg: ClothCfg, z0: float, cls: type) -> tuple[float, XpbdCloth]:
    """[s] until the sheet's mean height is within 1 mm of the ground, and the cloth after 1.5 s."""
    c = dropped(cfg, 0.6, z0, cls)
    landed = None
    for k in range(180):
        c.step(grasp(1))
        z = c.positions()[..., 2][c.active_mask()]
        if landed is None and float(z.mean()) < cfg.thickness + 1e-3:
            landed = (k + 1) * SIM.frame_dt
    assert landed is not None
    return landed, c


def test_flat_drop_with_air_is_slower_than_free_fall_and_lands_flat(xpbd_cls):
    cfg = replace(ClothCfg(), self_contact=False)
    t_air, c = time_to_land(cfg, 0.5, xpbd_cls)
    t_vacuum, _ = time_to_land(replace(cfg, air_density=0.0), 0.5, xpbd_cls)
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


def _vertical_gap(x: torch.Tensor, verts: torch.Tensor, tris: torch.Tensor, sign: float) -> torch.Tensor:
    """min over vertices above/below (sign +1/-1) triangles whose xy-projection contains them [m].

    x (N, 3) one cloth; verts (P,) and tris (F, 3) local ids; pairs within two grid rows are skipped
    (the fold itself, kept apart by the distance constraints, as in the solver).
    """
    p, t = x[verts], x[tris]  # (P, 3), (F, 3, 3)
    a, b, c = t[:, 0, :2], t[:, 1, :2], t[:, 2, :2]  # (F, 2)
    v0, v1 = b - a, c - a
    den = v0[:, 0] * v1[:, 1] - v0[:, 1] * v1[:, 0]  # (F,)
    d = p[:, None, :2] - a[None]  # (P, F, 2)
    u = (d[..., 0] * v1[:, 1] - d[..., 1] * v1[:, 0]) / den
    v = (v0[:, 0] * d[..., 1] - v0[:, 1] * d[..., 0]) / den
    inside = (u >= 0) & (v >= 0) & (u + v <= 1)
    z_tri = (1 - u - v) * t[:, 0, 2] + u * t[:, 1, 2] + v * t[:, 2, 2]  # (P, F)
    row_p, row_t = verts // 21, tris // 21
    far = ((row_p[:, None, None] - row_t[None]).abs() > 2).all(-1)  # (P, F)
    gap = sign * (p[:, None, 2] - z_tri)
    return gap[inside & far].min() if bool((inside & far).any()) else torch.tensor(float("inf"))


def min_layer_gap(c: XpbdCloth) -> float:
    """[m] smallest vertical distance between any vertex and another layer's triangle over/under it.

    Layers: rows 0-5 (bottom), 6-11, 12-17 (top); a negative value means layers interpenetrate.
    """
    x = c.positions()[0, : 18 * c.cols]
    tris = grid_triangles(18, c.cols)
    rows_of = tris // c.cols
    layer_of = rows_of // 6
    in_layer = (layer_of == layer_of[:, :1]).all(1)  # drops the fold cells
    gaps = []
    for lo in range(3):
        for hi in range(lo + 1, 3):
            t_lo = tris[in_layer & (layer_of[:, 0] == lo)]
            t_hi = tris[in_layer & (layer_of[:, 0] == hi)]
            v_lo = torch.arange(6 * lo * c.cols, 6 * (lo + 1) * c.cols)
            v_hi = torch.arange(6 * hi * c.cols, 6 * (hi + 1) * c.cols)
            gaps.append(_vertical_gap(x, v_hi, t_lo, 1.0))
            gaps.append(_vertical_gap(x, v_lo, t_hi, -1.0))
    return float(torch.stack(gaps).min())


def test_z_fold_keeps_layers_apart_with_self_contact(xpbd_cls):
    cfg = ClothCfg()
    c = z_folded(cfg, 0.15, xpbd_cls)
    gaps = []
    for _ in range(30):  # the gap every 4th frame (1/30 s) through the fall, landing and rest
        run(c, 4)
        gaps.append(min_layer_gap(c))
    z = c.positions()[0, : 18 * c.cols, 2]
    assert float(z.min()) == pytest.approx(cfg.thickness, abs=1e-4)  # landed
    assert min(gaps) >= cfg.thickness / 2
    assert int(c.contact_pairs()[1].sum()) == 0  # no pair dropped for capacity
    # negative control: without self-contact the layers fall through each other onto the ground
    off = z_folded(replace(cfg, self_contact=False), 0.15, xpbd_cls)
    run(off, 120)
    assert min_layer_gap(off) < cfg.thickness / 2


@pytest.mark.parametrize(("slide", "w_tri"), [(0.004, 0.0), (0.0005, 0.0), (0.004, 1.0)])
def test_layer_friction_is_coulomb_on_the_relative_slide(slide, w_tri):
    """One particle sliding ``slide`` [m] in a substep over a triangle (static if w_tri = 0).

    Coulomb: the relative tangential slide shrinks by mu * depth (dynamic) or vanishes if it is
    smaller (static); the normal component is untouched and momentum is shared by inverse mass.
    """
    import warp as wp

    from clothfling.sim.xpbd.contact import _layer_friction

    wp.init()

    @wp.kernel
    def apply(
        x: wp.array(dtype=wp.vec3),
        w: wp.array(dtype=float),
        xp: wp.array(dtype=wp.vec3),
        v: wp.array(dtype=wp.vec3),
        limit: float,
    ):
        tri, bary, n = wp.vec3i(1, 2, 3), wp.vec3(0.2, 0.3, 0.5), wp.vec3(0.0, 0.0, 1.0)
        _layer_friction(x, w, xp, v, 0.001, 0, tri, bary, n, limit)

    mu, depth = 0.5, 0.002
    start = torch.tensor([[0.02, 0.02, 0.003], [0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0]])
    end = start.clone()
    end[0, 0] += slide  # the particle slid along x; the triangle stayed
    x = wp.from_torch(end.clone(), dtype=wp.vec3)
    w = wp.from_torch(torch.tensor([1.0, w_tri, w_tri, w_tri]))
    vel = wp.from_torch(torch.zeros(4, 3), dtype=wp.vec3)
    xp = wp.from_torch(start.clone(), dtype=wp.vec3)  # start = x_pred - dt * v with v = 0
    wp.launch(apply, dim=1, inputs=[x, w, xp, vel, mu * depth], device="cpu")
    out = wp.to_torch(x)
    bary = torch.tensor([0.2, 0.3, 0.5])
    rel = (out[0] - start[0]) - (bary[:, None] * (out[1:] - start[1:])).sum(0)
    assert float(rel[0]) == pytest.approx(max(slide - mu * depth, 0.0), abs=1e-7)
    assert float(rel[1]) == pytest.approx(0.0, abs=1e-9) and float(out[0, 2]) == pytest.approx(0.003)
    if w_tri > 0:  # equal masses: the triangle is dragged along and linear momentum is conserved
        torch.testing.assert_close((out - end).sum(0), torch.zeros(3), atol=1e-7, rtol=0)


def test_self_friction_is_validated():
    with pytest.raises(ConfigError, match="cloth.self_friction"):
        ClothCfg(self_friction=-0.1)

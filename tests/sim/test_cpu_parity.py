"""Parity of the numba CPU path (``sim.xpbd.numba``) with the Warp kernels, feature by feature.

The CPU path repeats the Warp kernels' float32 operations in the same order, so each check runs the
same scene on both and asks for bitwise equal states; where a feature has a known answer (free fall,
a Coulomb slide, the stretch bound) the CPU path is also checked against it. The physics checks of
test_cloth.py and test_fidelity.py that take ``xpbd_cls`` run on both paths (``sim/conftest.py``).
"""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch
import warp as wp

from clothfling.bench import scenes
from clothfling.config import ClothCfg, ConfigError, SimCfg
from clothfling.sim import make_cloth
from clothfling.sim.base import flat_positions
from clothfling.sim.materials import SILK, TOWEL, EnvMaterials
from clothfling.sim.xpbd.numba.backend import XpbdCpuCloth
from clothfling.sim.xpbd.warp.backend import XpbdCloth
from support.cloth import edge_stretch, grasp, swing, z_folded

G = 9.81
SIM = SimCfg()
WARP = replace(SIM, cpu_impl="warp")


def both(cloth: ClothCfg, lengths: torch.Tensor, g0: torch.Tensor, sim: SimCfg = SIM):
    """The same cloths on the CPU path and on Warp's kernels."""
    return XpbdCpuCloth(cloth, sim, lengths, g0), XpbdCloth(cloth, replace(sim, cpu_impl="warp"), lengths, g0)


def assert_same(a, b) -> None:
    """Bitwise equal positions, velocities, flags and grasp state."""
    assert torch.equal(a.positions(), b.positions())
    assert torch.equal(a.velocities(), b.velocities())
    assert torch.equal(a.diverged(), b.diverged()) and torch.equal(a.grasped(), b.grasped())


def laid_flat(c, lengths: torch.Tensor, z: float, vel=(0.0, 0.0, 0.0)):
    """Snapshot of c's cloths released and laid flat at height z [m] with velocity vel [m/s]."""
    s = c.snapshot()
    s.positions = flat_positions(c.rows, c.cols, c.n_max, c.cloth.width, lengths, z)
    s.velocities = torch.where(c.active_mask()[..., None], torch.tensor(vel), 0.0)
    s.grasped[:] = False
    return s


def test_make_cloth_picks_the_cpu_path_by_default():
    lengths = torch.tensor([0.5])
    assert type(make_cloth(ClothCfg(), SIM, lengths, grasp(1))) is XpbdCpuCloth
    assert type(make_cloth(ClothCfg(), WARP, lengths, grasp(1))) is XpbdCloth
    with pytest.raises(ConfigError, match="sim.cpu_impl"):
        SimCfg(cpu_impl="c++")


def test_bench_swing_scene_half_a_second_matches_warp():
    # the bench's swing scene (hang, then the 1 Hz swing) for 0.5 s, air and self-contact on
    lengths = torch.linspace(0.45, 0.7, 5)
    g0 = scenes.grasp_from_mid(scenes.swing_mid(0.0, 5), 0.7)
    cpu, ref = both(ClothCfg(), lengths, g0)
    for c in (cpu, ref):
        scenes.hang(c, g0, SIM.frame_dt)
        for _, g, _ in scenes.swing_schedule(5, 0.7, 0.5, 0.0, SIM.frame_dt):
            c.step(g)
    assert float((cpu.positions() - ref.positions()).abs().max()) <= 1e-4  # the criterion
    assert_same(cpu, ref)  # and in fact bitwise


def test_two_blocks_with_padding_lanes_match_warp():
    # 17 envs: a full block of 16 lanes and one mostly padding; lengths differ, so rows are masked
    lengths = torch.linspace(0.45, 0.7, 17)
    cpu, ref = both(ClothCfg(), lengths, swing(0, 17))
    for k in range(30):
        cpu.step(swing(k, 17))
        ref.step(swing(k, 17))
    assert_same(cpu, ref)


def test_free_fall_matches_half_g_t2_and_warp():
    cfg = ClothCfg(air_density=0.0, self_contact=False, damping=0.0, spacing=0.1)
    lengths = torch.tensor([0.5, 0.7])
    cpu, ref = both(cfg, lengths, grasp(2, z=5.0))
    z0 = cpu.positions()[..., 2].clone()
    for c in (cpu, ref):
        c.set_grasped(torch.zeros(2, 2, dtype=torch.bool))
        for _ in range(30):
            c.step(grasp(2, z=5.0))
    drop = (z0 - cpu.positions()[..., 2])[cpu.active_mask()]
    t = 30 * SIM.frame_dt
    assert float((drop / (0.5 * G * t * t) - 1).abs().max()) < 0.01
    assert_same(cpu, ref)


def test_stretch_at_the_defaults_stays_small_and_matches_warp():
    lengths = torch.tensor([0.7, 0.45])
    cpu, ref = both(ClothCfg(), lengths, swing(0, 2))
    peak = 0.0
    for k in range(90):
        cpu.step(swing(k, 2))
        ref.step(swing(k, 2))
        if k >= 30:  # past the build's release-from-rest transient
            peak = max(peak, float(edge_stretch(cpu).max()))
    assert peak <= 1.05
    assert_same(cpu, ref)


def pair_lists(c, n: int) -> list[torch.Tensor]:
    """Env 0's first n (particle, triangle, side) contact pairs, in search order."""
    return [wp.to_torch(a)[:n] for a in (c._pair_p, c._pair_tri, c._pair_side)]


def test_self_contact_fold_matches_warp_pair_for_pair():
    ref = z_folded(ClothCfg(), 0.15)  # three layers falling onto each other (Warp)
    cpu = XpbdCpuCloth(ClothCfg(), SIM, torch.tensor([0.6]), grasp(1))
    cpu.restore(ref.snapshot(), torch.tensor([True]))
    seen = 0
    for _ in range(40):
        cpu.step(grasp(1))
        ref.step(grasp(1))
        n = int(ref.contact_pairs()[0][0])
        seen = max(seen, n)
        assert torch.equal(cpu.contact_pairs()[0], ref.contact_pairs()[0])
        assert all(torch.equal(a, b) for a, b in zip(pair_lists(cpu, n), pair_lists(ref, n), strict=True))
        assert_same(cpu, ref)
    assert seen > 100  # the layers touched: the comparison covered contact and layer friction


def test_friction_slide_matches_warp_and_coulomb():
    cfg = replace(ClothCfg(), self_contact=False)
    lengths = torch.tensor([0.5, 0.5])
    cpu, ref = both(cfg, lengths, grasp(2))
    for c in (cpu, ref):
        c.restore(laid_flat(c, lengths, cfg.thickness, (1.0, 0.0, 0.0)), torch.tensor([True, True]))
    x0 = cpu.positions()[..., 0][cpu.active_mask()].mean()
    for _ in range(60):
        cpu.step(grasp(2))
        ref.step(grasp(2))
    slide = float(cpu.positions()[..., 0][cpu.active_mask()].mean() - x0)
    assert abs(slide / (1.0 / (2 * cfg.friction * G)) - 1) < 0.05  # v0^2 / (2 mu g), see test_cloth
    assert_same(cpu, ref)


def test_nan_guard_flags_zeroes_and_freezes_only_the_poisoned_env():
    lengths = torch.tensor([0.5, 0.6, 0.7])
    cpu, ref = both(ClothCfg(), lengths, swing(0, 3))
    snap = cpu.snapshot()
    for c in (cpu, ref):
        c.positions()[1, 30, 0] = float("nan")
        c.velocities()[2, 40, 2] = float("inf")
    for k in range(5):
        cpu.step(swing(k, 3))
        ref.step(swing(k, 3))
        assert_same(cpu, ref)
    assert cpu.diverged().tolist() == [False, True, True]
    assert torch.isfinite(cpu.positions()).all() and float(cpu.velocities()[1:].abs().max()) == 0.0
    frozen = cpu.positions()[1:].clone()
    cpu.step(swing(5, 3))
    assert torch.equal(cpu.positions()[1:], frozen)  # flagged envs stay put until restored
    cpu.restore(snap, torch.tensor([False, True, True]))
    assert not cpu.diverged().any()
    cpu.step(swing(6, 3))
    assert not cpu.diverged().any()


def test_snapshot_restore_is_bitwise_and_runs_repeat():
    lengths = torch.tensor([0.5, 0.65])
    a = XpbdCpuCloth(ClothCfg(), SIM, lengths, swing(0, 2))
    for k in range(10):
        a.step(swing(k, 2))
    snap = a.snapshot()
    for k in range(20):
        a.step(swing(k, 2))
    first = a.positions().clone()
    a.restore(snap, torch.tensor([True, True]))
    assert torch.equal(a.positions(), snap.positions) and torch.equal(a.velocities(), snap.velocities)
    for k in range(20):
        a.step(swing(k, 2))
    assert torch.equal(a.positions(), first)


def test_two_threads_equal_one():
    lengths = torch.linspace(0.45, 0.7, 33)  # 3 blocks over 2 threads
    one = XpbdCpuCloth(ClothCfg(), replace(SIM, cpu_threads=1), lengths, swing(0, 33))
    two = XpbdCpuCloth(ClothCfg(), replace(SIM, cpu_threads=2), lengths, swing(0, 33))
    assert two._ranges == [(0, 2), (2, 1)]  # (first block, blocks) per thread
    for k in range(5):
        one.step(swing(k, 33))
        two.step(swing(k, 33))
    assert_same(one, two)


def test_two_materials_in_one_batch_match_warp():
    # silk and towel alternating in one 17-env batch (two blocks, padding lanes), air and self-contact on:
    # per-env density, compliances, damping and friction reach both paths' kernels as the same float32s
    lengths = torch.linspace(0.45, 0.7, 17)
    mats = EnvMaterials.fixed(SILK, 17).where(torch.arange(17) % 2 == 1, EnvMaterials.fixed(TOWEL, 17))
    cpu = XpbdCpuCloth(ClothCfg(), SIM, lengths, swing(0, 17), mats)
    ref = XpbdCloth(ClothCfg(), WARP, lengths, swing(0, 17), mats)
    for k in range(40):
        cpu.step(swing(k, 17))
        ref.step(swing(k, 17))
    assert_same(cpu, ref)
    silk, towel = cpu.masses()[0].sum(), cpu.masses()[1].sum()
    assert float(towel / silk) == pytest.approx(0.45 * float(lengths[1]) / (0.06 * 0.45), rel=1e-5)

"""Numerical checks of the XPBD cloth engine against known answers (CPU, small scenes).

The checks that take ``xpbd_cls`` run on Warp's kernels and again on the numba CPU path (``sim/conftest.py``).
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch

from clothfling.config import ClothCfg, ConfigError, SimCfg
from clothfling.sim import make_cloth
from clothfling.sim.base import ClothState, flat_positions
from clothfling.sim.materials import PAPER_PHYSX
from clothfling.sim.xpbd.shortcuts import xpbd_shortcuts
from clothfling.sim.xpbd.warp.backend import XpbdCloth
from support.cloth import edge_stretch, grasp, swing

G = 9.81
SIM = SimCfg()
NO_AIR = ClothCfg(air_density=0.0, self_contact=False)


def flat_state(c: XpbdCloth, z: float, lengths: torch.Tensor, vel=(0.0, 0.0, 0.0)) -> ClothState:
    """A released cloth laid flat at height z [m] (rows toward +x), all particles at velocity vel."""
    s = c.snapshot()
    s.positions = flat_positions(c.rows, c.cols, c.n_max, c.cloth.width, lengths, z)
    s.velocities = torch.where(c.active_mask()[..., None], torch.tensor(vel), 0.0)
    s.grasped[:] = False
    return s


def run(c: XpbdCloth, frames: int, g: torch.Tensor) -> None:
    for _ in range(frames):
        c.step(g)


def test_layout_masses_and_corners(xpbd_cls):
    lengths = torch.tensor([0.45, 0.7])
    c = xpbd_cls(ClothCfg(), SIM, lengths, grasp(2))
    assert c.cols == 21 and c.rows.tolist() == [14, 21] and c.n_max == 21 * 21
    total = c.masses().sum(1)  # Voronoi masses sum to density * W * L exactly
    torch.testing.assert_close(total, 0.2 * 0.7 * lengths, rtol=1e-5, atol=0)
    ci = c.corner_indices()
    assert ci.tolist() == [[0, 20, 13 * 21, 13 * 21 + 20], [0, 20, 420, 440]]
    x = c.positions()
    torch.testing.assert_close(x[0, ci[0, :2]], grasp(2)[0])
    torch.testing.assert_close(x[0, ci[0, 2], 2], torch.tensor(1.0 - 0.45))  # hangs straight down
    assert c.active_mask().sum(1).tolist() == [14 * 21, 21 * 21]
    assert x.data_ptr() == c.positions().data_ptr()  # zero-copy view, no host copies


def test_bad_input_raises_naming_the_field():
    with pytest.raises(ConfigError, match="lengths"):
        XpbdCloth(ClothCfg(), SIM, torch.tensor([0.9]), grasp(1))
    with pytest.raises(ConfigError, match="grasp_w"):
        XpbdCloth(ClothCfg(), SIM, torch.tensor([0.5]), torch.zeros(1, 3))
    with pytest.raises(ConfigError, match="cloth.bend_compliance"):
        ClothCfg(bend_compliance=-1.0)


def test_free_fall_matches_half_g_t2(xpbd_cls):
    # symplectic Euler over n substeps falls g dt^2 n(n+1)/2: relative error 1/n = 0.2 % here
    cfg = replace(NO_AIR, damping=0.0, spacing=0.1)
    c = xpbd_cls(cfg, SIM, torch.tensor([0.5, 0.7]), grasp(2, z=5.0))
    z0 = c.positions()[..., 2].clone()
    c.set_grasped(torch.zeros(2, 2, dtype=torch.bool))
    frames = 30
    run(c, frames, grasp(2, z=5.0))
    t = frames * SIM.frame_dt
    drop = (z0 - c.positions()[..., 2])[c.active_mask()]
    expected = 0.5 * G * t * t
    assert float((drop / expected - 1).abs().max()) < 0.01


def test_hanging_cloth_comes_to_rest_with_small_stretch(xpbd_cls):
    c = xpbd_cls(ClothCfg(self_contact=False), SIM, torch.tensor([0.7]), grasp(1))
    ke, stretch = [], []
    for k in range(240):
        c.step(grasp(1))
        if k >= 30:  # past the release-from-rest-length transient of the build
            stretch.append(float(edge_stretch(c)[0]))
        ke.append(float((0.5 * c.masses() * (c.velocities() ** 2).sum(-1)).sum()))
    assert max(stretch) <= 1.05
    assert ke[-1] < 0.05 * max(ke) and sum(ke[-30:]) < sum(ke[-60:-30])


def test_flat_drop_lands_flat(xpbd_cls):
    c = xpbd_cls(NO_AIR, SIM, torch.tensor([0.6]), grasp(1))
    c.restore(flat_state(c, 0.2, torch.tensor([0.6])), torch.tensor([True]))
    run(c, 90, grasp(1))
    z = c.positions()[..., 2][c.active_mask()]
    th = NO_AIR.thickness
    assert abs(float(z.mean()) - th) < 1e-4 and float(z.max()) < th + 1e-3


def test_friction_slide_distance(xpbd_cls):
    # Ground contact removes mu * depth of slide per substep with depth = g dt^2 from gravity, i.e. a
    # deceleration of exactly mu g (error < one substep's slide, ~0.5 mm). Velocity damping 0.2/s adds
    # ~ (2/3) d v0 / (mu g) = 2.7 % shorter slide; aero does nothing to in-plane motion of a flat
    # sheet. Hence a 5 % tolerance at the default material.
    cfg = replace(ClothCfg(), self_contact=False)
    v0 = 1.0
    c = xpbd_cls(cfg, SIM, torch.tensor([0.5]), grasp(1))
    c.restore(flat_state(c, cfg.thickness, torch.tensor([0.5]), (v0, 0.0, 0.0)), torch.tensor([True]))
    x0 = c.positions()[..., 0][c.active_mask()].mean()
    run(c, 60, grasp(1))
    slide = float(c.positions()[..., 0][c.active_mask()].mean() - x0)
    assert float(c.velocities().norm(dim=-1).max()) < 5e-3  # at rest: the comparison is of statics
    expected = v0 * v0 / (2 * cfg.friction * G)
    assert abs(slide / expected - 1) < 0.05


def test_heterogeneous_batch_equals_each_cloth_alone(xpbd_cls):
    lengths = torch.tensor([0.45, 0.58, 0.7])
    batch = xpbd_cls(ClothCfg(), SIM, lengths, swing(0, 3))
    run_swing = [swing(k, 3) for k in range(40)]
    for g in run_swing:
        batch.step(g)
    for e in range(3):
        alone = xpbd_cls(ClothCfg(), SIM, lengths[e : e + 1], swing(0, 3)[e : e + 1])
        for g in run_swing:
            alone.step(g[e : e + 1])
        assert torch.equal(alone.positions()[0], batch.positions()[e])
        assert torch.equal(alone.velocities()[0], batch.velocities()[e])


def test_restore_reproduces_state_and_runs_are_deterministic():
    lengths = torch.tensor([0.5, 0.65])
    a = make_cloth(ClothCfg(), SIM, lengths, swing(0, 2))
    run(a, 10, swing(0, 2))
    snap = a.snapshot()
    for k in range(20):
        a.step(swing(k, 2))
    first = a.positions().clone()
    a.restore(snap, torch.tensor([True, True]))
    torch.testing.assert_close(a.positions(), snap.positions, rtol=0, atol=0)
    for k in range(20):
        a.step(swing(k, 2))
    assert torch.equal(a.positions(), first)
    b = make_cloth(ClothCfg(), SIM, lengths, swing(0, 2))  # a fresh instance, same inputs
    run(b, 10, swing(0, 2))
    for k in range(20):
        b.step(swing(k, 2))
    assert torch.equal(b.positions(), first)


def test_release_and_reshape_subset(xpbd_cls):
    c = xpbd_cls(NO_AIR, SIM, torch.tensor([0.5, 0.6]), grasp(2))
    c.set_grasped(torch.tensor([[True, False], [True, True]]))
    run(c, 12, grasp(2))
    x = c.positions()
    assert float(x[0, 20, 2]) < 0.99 and float(x[1, 20, 2]) == pytest.approx(1.0)
    assert float(x[0, 0, 2]) == pytest.approx(1.0)
    keep = x[1].clone()
    c.reshape(torch.tensor([True, False]), torch.tensor([0.7, 0.45]), grasp(2, z=0.9))
    assert c.rows.tolist() == [21, 18] and c.grasped()[0].all()
    assert torch.equal(c.positions()[1], keep)
    torch.testing.assert_close(c.masses()[0].sum(), torch.tensor(0.2 * 0.7 * 0.7))


def test_divergence_guard_flags_only_the_poisoned_env(xpbd_cls):
    lengths = torch.tensor([0.5, 0.6, 0.7])
    clean = xpbd_cls(ClothCfg(), SIM, lengths, swing(0, 3))
    bad = xpbd_cls(ClothCfg(), SIM, lengths, swing(0, 3))
    snap = bad.snapshot()
    bad.positions()[1, 30, 0] = float("nan")
    for k in range(5):
        clean.step(swing(k, 3))
        bad.step(swing(k, 3))
    assert bad.diverged().tolist() == [False, True, False]
    assert not clean.diverged().any()
    for e in (0, 2):
        assert torch.equal(bad.positions()[e], clean.positions()[e])
    assert torch.isfinite(bad.positions()).all() and float(bad.velocities()[1].abs().max()) == 0.0
    bad.restore(snap, torch.tensor([False, True, False]))
    assert not bad.diverged().any()


@pytest.mark.parametrize("impl", ["warp", "numba"])
def test_freeze_holds_envs_and_their_divergence_until_restored(impl):
    """A frozen env stays where it was while the others run on bitwise as without the freeze; a
    frozen env keeps what diverged() said at the freeze, and restore brings it back to life."""
    lengths = torch.tensor([0.5, 0.6, 0.7])
    sim = replace(SIM, cpu_impl=impl)
    c, ref = (make_cloth(ClothCfg(), sim, lengths, swing(0, 3)) for _ in range(2))
    snap = c.snapshot()
    for cloth in (c, ref):
        cloth.positions()[2, 30, 0] = float("nan")
        run(cloth, 3, swing(3, 3))
    held = c.positions()[0].clone()
    c.freeze(torch.tensor([True, False, True]))
    for k in range(4, 9):
        c.step(swing(k, 3))
        ref.step(swing(k, 3))
    assert torch.equal(c.positions()[0], held) and not torch.equal(ref.positions()[0], held)
    assert torch.equal(c.positions()[1], ref.positions()[1])
    assert c.diverged().tolist() == [False, False, True] == ref.diverged().tolist()
    for cloth in (c, ref):
        cloth.restore(snap, torch.ones(3, dtype=torch.bool))
        run(cloth, 3, swing(3, 3))
    assert not c.diverged().any() and torch.equal(c.positions(), ref.positions())


def test_two_cpu_threads_equal_one():
    lengths = torch.tensor([0.45, 0.5, 0.6, 0.7, 0.55])
    one = XpbdCloth(ClothCfg(), SIM, lengths, swing(0, 5))
    two = XpbdCloth(ClothCfg(), replace(SIM, cpu_threads=2), lengths, swing(0, 5))
    assert two._ranges == [(0, 2), (2, 3)]
    for k in range(10):
        one.step(swing(k, 5))
        two.step(swing(k, 5))
    assert torch.equal(one.positions(), two.positions())


def _energy_minimum(c: XpbdCloth, cfg: ClothCfg) -> torch.Tensor:
    """(n, 3) [m] static equilibrium of env 0's springs under gravity, by minimising their energy.

    E = sum 1/2 C^2 / alpha over the structural, shear and skip-one springs - sum m g z, with the two
    grasped corners fixed: the state a converged compliant (XPBD) solve must come to rest in.
    """
    r, cols = int(c.rows[0]), c.cols
    dx, dy = (float(v) for v in c._t["rest"][0])
    x0 = c.positions()[0, : r * cols].double().reshape(r, cols, 3)
    m = c.masses()[0, : r * cols].double().reshape(r, cols)
    free = torch.ones(r, cols, dtype=torch.bool)
    free[0, 0] = free[0, -1] = False
    springs = [  # (slice a, slice b, rest, compliance)
        ((slice(None), slice(0, -1)), (slice(None), slice(1, None)), dx, cfg.stretch_compliance),
        ((slice(0, -1), slice(None)), (slice(1, None), slice(None)), dy, cfg.stretch_compliance),
        (
            (slice(0, -1), slice(0, -1)),
            (slice(1, None), slice(1, None)),
            math.hypot(dx, dy),
            cfg.shear_compliance,
        ),
        (
            (slice(0, -1), slice(1, None)),
            (slice(1, None), slice(0, -1)),
            math.hypot(dx, dy),
            cfg.shear_compliance,
        ),
        ((slice(None), slice(0, -2)), (slice(None), slice(2, None)), 2 * dx, cfg.bend_compliance),
        ((slice(0, -2), slice(None)), (slice(2, None), slice(None)), 2 * dy, cfg.bend_compliance),
    ]
    q = x0[free].clone().requires_grad_(True)
    opt = torch.optim.LBFGS([q], max_iter=2000, tolerance_grad=1e-12, line_search_fn="strong_wolfe")

    def energy() -> torch.Tensor:
        x = x0.clone()
        x[free] = q
        e = (m * G * x[..., 2]).sum()
        for a, b, rest, alpha in springs:
            e = e + (0.5 / alpha) * ((x[a] - x[b]).norm(dim=-1) - rest).pow(2).sum()
        return e

    def closure():
        opt.zero_grad()
        e = energy()
        e.backward()
        return e

    opt.step(closure)
    x = x0.clone()
    x[free] = q.detach()
    return x.reshape(-1, 3)


@pytest.mark.parametrize(("iterations", "shortcuts"), [(1, True), (8, True), (8, False)])
def test_compliant_cloth_rests_at_its_energy_minimum_at_any_iteration_count(iterations, shortcuts):
    # soft springs: XPBD with accumulated multipliers comes to rest within 0.02-0.14 mm of the
    # compliant equilibrium (measured); restarting them every sweep (PBD with compliance, the solver
    # before) made 8 sweeps stiffer and missed it by 16 mm
    cfg = replace(
        NO_AIR,
        length_min=0.7,
        spacing=0.1,
        stretch_compliance=0.02,
        shear_compliance=0.05,
        bend_compliance=0.5,
        damping=8.0,
    )
    c = XpbdCloth(cfg, SimCfg(iterations=iterations, xpbd_shortcuts=shortcuts), torch.tensor([0.7]), grasp(1))
    assert c.shortcuts == ((1, 0) if shortcuts else (0, 0))  # soft bend once; stretch keeps lambda
    run(c, 600, grasp(1))
    ref = _energy_minimum(c, cfg)
    sim = c.positions()[0, : ref.shape[0]].double()
    assert float((sim - ref).norm(dim=-1).max()) < 2e-3
    assert float(c.velocities().norm(dim=-1).max()) < 5e-3  # at rest: the comparison is of statics


def test_xpbd_shortcut_thresholds():
    # alpha-tilde / (w_i + w_j): near-rigid below 1e-3, soft above 20 (sim.xpbd.shortcuts.NEAR_RIGID, SOFT)
    assert xpbd_shortcuts(a_stretch=1.1, a_bend=3.9e3, w_min=1000.0, w_max=100.0) == (0, 0)
    assert xpbd_shortcuts(a_stretch=0.9, a_bend=4.1e3, w_min=1000.0, w_max=100.0) == (1, 1)
    assert xpbd_shortcuts(a_stretch=1.1, a_bend=4.1e3, w_min=1000.0, w_max=100.0) == (1, 0)
    cotton = XpbdCloth(ClothCfg(), SimCfg(), torch.tensor([0.45, 0.7]), grasp(2))
    assert cotton.shortcuts == (1, 1)
    physx = XpbdCloth(PAPER_PHYSX, SimCfg(), torch.tensor([0.45, 0.7]), grasp(2))
    assert physx.shortcuts == (0, 1)  # its 500 N/m bend is not soft: every sweep projects it
    exact = XpbdCloth(ClothCfg(), SimCfg(xpbd_shortcuts=False), torch.tensor([0.45, 0.7]), grasp(2))
    assert exact.shortcuts == (0, 0)


def test_shortcuts_keep_the_hanging_cloths_shape(xpbd_cls):
    # a hanging cotton cloth sags for 1 s with and without the shortcuts: measured 1-4 um apart,
    # while a 1 um nudge of the start alone moves the same cloth ~1 cm (it buckles another way)
    lengths = torch.tensor([0.7, 0.45])
    fast, exact = (xpbd_cls(ClothCfg(), SimCfg(xpbd_shortcuts=f), lengths, grasp(2)) for f in (True, False))
    run(fast, 120, grasp(2))
    run(exact, 120, grasp(2))
    assert float((fast.positions() - exact.positions()).norm(dim=-1).max()) < 2e-5
    assert float(exact.velocities().norm(dim=-1).max()) < 0.01

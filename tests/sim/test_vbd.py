"""Newton VBD reference backend: interface contract, hanging stretch, pinning, release, restore."""

import pytest
import torch

from clothfling.config import ClothCfg, ConfigError, SimCfg
from clothfling.sim import grid_triangles

CLOTH = ClothCfg()
SIM = SimCfg(backend="vbd")
LENGTHS = torch.tensor([0.70, 0.45])  # (E,) [m]: heterogeneous worlds
GRASP = torch.tensor(
    [[[0.0, -0.35, 0.9], [0.0, 0.35, 0.9]], [[0.5, -0.35, 0.8], [0.5, 0.35, 0.8]]]
)  # (E,2,3)


@pytest.fixture(scope="module")
def vbd():
    from clothfling.sim.vbd.backend import VbdCloth

    return VbdCloth(CLOTH, SIM, LENGTHS, GRASP)


def test_layout_and_build_pose(vbd):
    e, cols = 2, 21
    assert vbd.cols == cols and vbd.rows.tolist() == [21, 14] and vbd.n_max == 21 * 21
    x = vbd.positions()  # (E, n_max, 3)
    assert x.shape == (e, vbd.n_max, 3) and vbd.velocities().shape == x.shape
    active = vbd.active_mask()
    assert active.sum(1).tolist() == [21 * 21, 14 * 21]
    corners = vbd.corner_indices()
    assert corners.tolist() == [[0, 20, 420, 440], [0, 20, 273, 293]]
    for k in range(e):
        torch.testing.assert_close(x[k, corners[k, :2]], GRASP[k])
        rows = int(vbd.rows[k])
        grid = x[k, : rows * cols].reshape(rows, cols, 3)
        # hanging straight down from row 0: x constant, y along the columns, z falls by row
        torch.testing.assert_close(grid[..., 0], torch.full((rows, cols), float(GRASP[k, 0, 0])))
        dz = float(LENGTHS[k]) / (rows - 1)
        expect_z = GRASP[k, 0, 2] - dz * torch.arange(rows).unsqueeze(1).expand(rows, cols)
        torch.testing.assert_close(grid[..., 2], expect_z, atol=1e-5, rtol=0)
        torch.testing.assert_close(grid[-1, -1, 1], torch.tensor(0.35), atol=1e-5, rtol=0)


def test_hanging_stays_attached_and_stretch_bounded(vbd):
    for _ in range(40):
        vbd.step(GRASP)
    x = vbd.positions()
    corners = vbd.corner_indices()
    for k in range(2):
        torch.testing.assert_close(x[k, corners[k, :2]], GRASP[k])  # pinned exactly
        real = x[k][vbd.active_mask()[k]]
        assert torch.isfinite(real).all()
        assert real[:, 2].min() > GRASP[k, 0, 2] - LENGTHS[k] - 0.05  # hangs, does not fall away
    stretch = vbd.max_stretch()  # (E,)
    assert (stretch < 1.05).all(), stretch  # the engine issue's 5 % bound
    assert not vbd.diverged().any()


def test_restore_is_exact_and_masked(vbd):
    snap = vbd.snapshot()
    target = GRASP.clone()
    target[:, :, 0] += 0.05  # move the grippers so every env changes
    for _ in range(3):
        vbd.step(target)
    moved = vbd.positions().clone()
    vbd.restore(snap, torch.tensor([True, False]))
    assert torch.equal(vbd.positions()[0], snap.positions[0])
    assert torch.equal(vbd.velocities()[0], snap.velocities[0])
    assert torch.equal(vbd.positions()[1], moved[1])
    vbd.restore(snap, torch.tensor([True, True]))


def test_freeze_keeps_the_divergence_seen_before_it(vbd):
    """VBD steps a frozen env on (one Newton model), but its divergence stays as at the freeze."""
    snap = vbd.snapshot()
    vbd.freeze(torch.tensor([False, True]))
    vbd.positions()[:, 5, 2] = float("nan")  # a poisoned particle in each env
    vbd.step(GRASP)
    assert vbd.diverged().tolist() == [True, False]
    vbd.restore(snap, torch.tensor([True, True]))
    vbd.positions()[1, 5, 2] = float("nan")
    vbd.step(GRASP)
    assert vbd.diverged().tolist() == [False, True]
    vbd.restore(snap, torch.tensor([True, True]))


def test_release_drops_the_corner(vbd):
    vbd.set_grasped(torch.tensor([[False, True], [True, True]]))
    z0 = vbd.positions()[0, 0, 2].item()
    for _ in range(12):  # 0.1 s
        vbd.step(GRASP)
    assert vbd.positions()[0, 0, 2].item() < z0 - 0.01  # a freed corner falls
    torch.testing.assert_close(vbd.positions()[1, 0], GRASP[1, 0])  # other env untouched
    vbd.set_grasped(torch.ones(2, 2, dtype=torch.bool))


def test_bad_input_names_the_field(vbd):
    from clothfling.sim.vbd.backend import VbdCloth

    with pytest.raises(ConfigError, match="grasp_w"):
        vbd.step(GRASP[:, :1])
    with pytest.raises(ConfigError, match="lengths"):
        VbdCloth(CLOTH, SIM, torch.tensor([0.9, 0.5]), GRASP)
    with pytest.raises(ConfigError, match="vbd.iterations"):
        VbdCloth(CLOTH, SIM, LENGTHS, GRASP, iterations=0)
    with pytest.raises(ConfigError, match="sim.vbd_contact_ke"):
        SimCfg(backend="vbd", vbd_contact_ke=0.0)


def test_grid_colouring_separates_every_spring_and_triangle():
    from clothfling.sim.vbd.model import grid_colouring, spring_pairs

    e, rows_max, cols = 2, 7, 5
    groups = grid_colouring(e, rows_max, cols)
    colour = torch.full((e * rows_max * cols,), -1)
    for c, idx in enumerate(groups):
        colour[torch.as_tensor(idx)] = c
    assert (colour >= 0).all()  # every particle coloured exactly once
    assert sum(len(g) for g in groups) == e * rows_max * cols
    pairs = torch.cat([torch.as_tensor(p) for p, _ in spring_pairs(rows_max, cols)])  # (K, 2)
    tris = grid_triangles(rows_max, cols, "cpu")  # (F, 3)
    tri_edges = torch.cat([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [0, 2]]])
    for world in range(e):
        off = world * rows_max * cols
        for a, b in torch.cat([pairs, tri_edges]).tolist():
            assert colour[off + a] != colour[off + b], (a, b)


def test_spring_model_matches_the_xpbd_constraint_set():
    from clothfling.sim.vbd.model import spring_pairs

    rows, cols = 4, 3
    kinds = {kind: 0 for _, kind in spring_pairs(rows, cols)}
    for pairs, kind in spring_pairs(rows, cols):
        kinds[kind] += len(pairs)
    assert kinds == {
        "stretch": rows * (cols - 1) + (rows - 1) * cols,
        "shear": 2 * (rows - 1) * (cols - 1),
        "bend": rows * (cols - 2) + (rows - 2) * cols,
    }


def test_neo_hookean_material_is_selectable():
    from dataclasses import replace

    from clothfling.sim.vbd.backend import VbdCloth

    neo = VbdCloth(CLOTH, replace(SIM, vbd_material="neo-hookean"), LENGTHS[1:], GRASP[1:])
    for _ in range(20):
        neo.step(GRASP[1:])
    assert not neo.diverged().any() and bool((neo.max_stretch() < 1.05).all())
    with pytest.raises(ConfigError, match="sim.vbd_material"):
        replace(SIM, vbd_material="rubber")


def test_ground_friction_slide_matches_coulomb():
    # A flat sheet sliding from 1 m/s stops after v0^2 / (2 mu g) (0.102 m at mu 0.5). VBD's friction
    # is mu times the contact penalty's force, so it holds only with a stiff enough penalty: at the
    # default 1e4 N/m it slid 0.93x (damping 0.2/s alone accounts for ~3 % less); at 1e3, 3.0x.
    from dataclasses import replace

    from clothfling.sim.base import flat_positions
    from clothfling.sim.vbd.backend import VbdCloth

    cfg = replace(CLOTH, self_contact=False)
    lengths = torch.tensor([0.5])
    c = VbdCloth(cfg, SIM, lengths, GRASP[:1])
    s = c.snapshot()
    s.positions = flat_positions(c.rows, c.cols, c.n_max, cfg.width, lengths, cfg.thickness)
    s.velocities = torch.where(c.active_mask()[..., None], torch.tensor([1.0, 0.0, 0.0]), 0.0)
    s.grasped[:] = False
    c.restore(s, torch.tensor([True]))
    active = c.active_mask()
    x0 = c.positions()[..., 0][active].mean()
    for _ in range(48):  # 0.4 s: the analytic stop is at 0.20 s
        c.step(GRASP[:1])
    slide = float(c.positions()[..., 0][active].mean() - x0)
    assert float(c.velocities()[active].norm(dim=-1).max()) < 5e-3
    assert 0.85 < slide / (1.0 / (2 * cfg.friction * 9.81)) < 1.02

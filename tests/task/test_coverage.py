"""Coverage, flipped fraction and overlap ratio on analytic cloth shapes built by hand."""

import math

import pytest
import torch

from clothfling.config import CoverageCfg
from clothfling.sim.base import collapse_padding, grid_triangles
from clothfling.task.coverage import (
    coverage,
    covered_area,
    overlap_ratio,
    raster_error_bound,
)
from clothfling.task.mesh import flipped_fraction, triangle_areas

ROWS, COLS = 21, 21
L, W = 0.6, 0.7  # [m] cloth length (x once laid) and width (y)
AREA = L * W  # [m^2]
Z0 = 0.004  # [m] a resting particle: one cloth thickness above the ground
TRIS = grid_triangles(ROWS, COLS)  # (F, 3)


def flat_grid(rows: int = ROWS, length: float = L) -> torch.Tensor:
    """(rows, COLS, 3) [m] the sheet laid flat as after a good fling: rows toward +x, col 0 at y = -W/2."""
    r, c = torch.meshgrid(torch.arange(rows), torch.arange(COLS), indexing="ij")
    x = r.double() * length / (rows - 1)
    y = -W / 2 + c.double() * W / (COLS - 1)
    return torch.stack([x, y, torch.full_like(x, Z0)], dim=-1)


def batch(*grids: torch.Tensor) -> torch.Tensor:
    """(E, N, 3) [m] from (rows, cols, 3) grids."""
    return torch.stack([g.reshape(-1, 3) for g in grids], 0)


def moved(g: torch.Tensor, yaw_deg: float, shift: tuple[float, float]) -> torch.Tensor:
    """Rotate a grid about z and shift it in x, y (so the raster is not aligned with the cloth)."""
    a = math.radians(yaw_deg)
    rot = torch.tensor([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]]).double()
    return g @ rot.T + torch.tensor([shift[0], shift[1], 0.0]).double()


def folded_in_half() -> torch.Tensor:
    """Rows past the middle folded back over the first half, one thickness higher (seen upside down)."""
    g = flat_grid()
    mid = (ROWS - 1) // 2
    r = torch.arange(ROWS)
    back = r > mid
    g[back, :, 0] = g[(2 * mid - r[back]), :, 0]
    g[back, :, 2] = 2 * Z0
    return g


def cov(v: torch.Tensor, **kw) -> torch.Tensor:
    return coverage(v, TRIS, torch.full((v.shape[0],), AREA, dtype=torch.float64), **kw)


def test_flat_on_ground_full_coverage_any_pose():
    v = batch(flat_grid(), moved(flat_grid(), 17.0, (0.31, -0.123)), moved(flat_grid(), -63.0, (5.0, -3.0)))
    for height_aware in (True, False):
        c = cov(v, height_aware=height_aware)  # (3,)
        assert c.shape == (3,)
        assert torch.allclose(c, torch.ones(3, dtype=c.dtype), atol=0.01), c
    assert torch.allclose(overlap_ratio(v, TRIS), torch.ones(3, dtype=torch.float64), atol=0.01)
    assert torch.equal(flipped_fraction(v, TRIS), torch.zeros(3, dtype=torch.float64))


def test_folded_in_half():
    v = batch(folded_in_half(), moved(folded_in_half(), 40.0, (0.2, 0.1)))
    for height_aware in (True, False):
        assert torch.allclose(cov(v, height_aware=height_aware), torch.full((2,), 0.5).double(), atol=0.02)
    assert torch.allclose(overlap_ratio(v, TRIS), torch.full((2,), 2.0).double(), atol=0.04)
    # the fold row slopes up one thickness over a 30 mm cell: 0.5 plus ~1e-4
    assert torch.allclose(flipped_fraction(v, TRIS), torch.full((2,), 0.5).double(), atol=1e-3)


def test_flat_in_the_air_counts_only_when_projected():
    g = flat_grid()
    g[..., 2] = 0.10
    v = batch(g)
    assert cov(v, height_aware=True).item() == 0.0
    assert cov(v, height_aware=False).item() == pytest.approx(1.0, abs=0.01)


def test_ground_band_boundary():
    g = flat_grid()
    g[..., 2] = 0.012
    v = batch(g)
    assert cov(v, ground_band=0.015).item() == pytest.approx(1.0, abs=0.01)
    assert cov(v, ground_band=0.010).item() == 0.0


def test_tilted_60_deg_one_edge_on_ground():
    g = flat_grid()
    a = math.radians(60.0)
    s = g[..., 0].clone()  # distance along the cloth from the edge on the ground [m]
    g[..., 0], g[..., 2] = s * math.cos(a), s * math.sin(a)
    v = batch(g)
    assert cov(v, height_aware=False).item() == pytest.approx(math.cos(a), abs=0.01)
    # One row of triangles rises 30 mm > the 15 mm band: nothing lies on the ground.
    assert cov(v, height_aware=True).item() == 0.0


def test_crumpled_pile_far_below_half():
    gen = torch.Generator().manual_seed(3)
    pile = 0.06 * torch.randn(ROWS * COLS, 3, generator=gen, dtype=torch.float64)  # (N, 3) [m]
    pile[:, 2] = pile[:, 2].abs().clamp(max=0.012)
    v = pile.unsqueeze(0) + torch.tensor([0.3, 0.0, 0.0]).double()
    for height_aware in (True, False):
        c = cov(v, height_aware=height_aware).item()
        assert 0.0 < c < 0.2, c


def test_padding_rows_change_nothing():
    rows = 14
    real = flat_grid(rows, length=L * (rows - 1) / (ROWS - 1))
    real = moved(real, 25.0, (0.1, 0.2))
    real[rows // 2 :, :, 2] += 0.05  # part lifted so height-aware and projected differ
    padded = torch.zeros(1, ROWS * COLS, 3, dtype=torch.float64)
    padded[0, : rows * COLS] = real.reshape(-1, 3)
    padded = collapse_padding(padded, torch.tensor([rows]), COLS)  # (1, N, 3)
    tris_real = grid_triangles(rows, COLS)
    for height_aware in (True, False):
        a_pad = covered_area(padded, TRIS, height_aware=height_aware)
        a_real = covered_area(real.reshape(1, -1, 3), tris_real, height_aware=height_aware)
        assert torch.equal(a_pad, a_real)
    assert torch.allclose(flipped_fraction(padded, TRIS), flipped_fraction(real.reshape(1, -1, 3), tris_real))
    assert torch.allclose(overlap_ratio(padded, TRIS), overlap_ratio(real.reshape(1, -1, 3), tris_real))


def test_flipped_sheet():
    g = flat_grid()
    g[..., 1] = -g[..., 1]  # turned over about the x axis: col 0 now at y = +W/2, lying upside down
    v = batch(g)
    assert flipped_fraction(v, TRIS).item() == pytest.approx(1.0, abs=1e-12)
    assert cov(v).item() == pytest.approx(1.0, abs=0.01)


def test_batched_equals_per_env_loop_and_bad_env_isolated():
    g_air = flat_grid()
    g_air[..., 2] = 0.1
    g_nan = flat_grid()
    g_nan[3, 4] = float("nan")
    g_far = flat_grid()
    g_far[0, 0] = torch.tensor(
        [1e6, 1e6, 0.0]
    ).double()  # exploded vertex: raster capped at max_extent, finite
    grids = [moved(flat_grid(), 33.0, (0.0, 0.5)), folded_in_half(), g_air, g_nan, g_far]
    v = batch(*grids)
    for height_aware in (True, False):
        c = cov(v, height_aware=height_aware)
        loop = torch.cat([cov(batch(g), height_aware=height_aware) for g in grids])
        assert torch.equal(c, loop)
        assert torch.isfinite(c).all()
        # the NaN vertex removes only its 6 incident triangles' worth of area (< 2 cells of 35 mm)
        assert c[3].item() == pytest.approx(1.0, abs=6 * 0.035**2 / 2 / AREA + 0.01)


def test_chunked_envs_match_one_pass(monkeypatch):
    import clothfling.task.coverage as cov_mod

    v = batch(*[moved(flat_grid(), 11.0 * k, (0.1 * k, 0.0)) for k in range(5)], folded_in_half())
    one_pass = covered_area(v, TRIS, height_aware=False)
    monkeypatch.setattr(cov_mod, "_MAX_CELLS_PER_CHUNK", 100_000)  # ~ one env per chunk
    assert torch.equal(covered_area(v, TRIS, height_aware=False), one_pass)


def test_raster_error_bound_random_triangles():
    gen = torch.Generator().manual_seed(1)
    v = torch.rand(50, 3, 3, generator=gen, dtype=torch.float64) * 0.2  # (E, 3, 3) [m] one triangle each
    v[..., 2] = 0.0
    tri = torch.tensor([[0, 1, 2]])
    cell = CoverageCfg.cell
    e = v[:, [1, 2, 0]] - v
    exact = 0.5 * (e[:, 0, 0] * e[:, 2, 1] - e[:, 0, 1] * e[:, 2, 0]).abs()  # (E,) [m^2]
    perimeter = torch.linalg.vector_norm(e, dim=-1).sum(1)  # (E,) [m]
    raster = covered_area(v, tri, height_aware=False)
    # each outline cell is mis-classified by at most one cell area; cells per unit outline <= sqrt(2)/cell
    bound = math.sqrt(2) * perimeter * cell + 4 * cell**2
    assert ((raster - exact).abs() <= bound).all()


def stretched(sx: float, sy: float) -> torch.Tensor:
    """The flat sheet stretched by sx along x and sy along y (3-D area sx * sy * W * L)."""
    g = flat_grid()
    g[..., 0] *= sx
    g[..., 1] *= sy
    return g


def jittered(seed: int) -> torch.Tensor:
    """A random near-flat state: xy jitter of 1/4 spacing, z uniform in [0, 20] mm, so some triangles
    leave the 15 mm band, some fold over, and the mesh stretches a little."""
    gen = torch.Generator().manual_seed(seed)
    g = flat_grid()
    g[..., :2] += 0.25 * (L / (ROWS - 1)) * torch.randn(ROWS, COLS, 2, generator=gen, dtype=torch.float64)
    g[..., 2] = 0.02 * torch.rand(ROWS, COLS, generator=gen, dtype=torch.float64)
    return g


def crumpled(seed: int) -> torch.Tensor:
    """A random pile: every particle independently scattered, most triangles overlapping."""
    gen = torch.Generator().manual_seed(seed)
    pile = 0.06 * torch.randn(ROWS, COLS, 3, generator=gen, dtype=torch.float64)  # (R, C, 3) [m]
    pile[..., 2] = pile[..., 2].abs().clamp(max=0.012)
    return pile + torch.tensor([0.3, 0.0, 0.0]).double()


def test_coverage_bounded_by_mesh_area_plus_raster_error():
    """Coverage exceeds 1 only by the cloth's stretch: the union of the projected triangles is no larger
    than the mesh's 3-D area, and the raster adds at most ``raster_error_bound`` (argued there)."""
    states = {
        "flat": flat_grid(),
        "flat rotated": moved(flat_grid(), 17.0, (0.31, -0.123)),
        "stretched 1.25 x 1.1": moved(stretched(1.25, 1.1), -40.0, (0.05, 0.2)),
        "stretched 0.9 x 1.2": stretched(0.9, 1.2),
        "folded": folded_in_half(),
        "folded rotated": moved(folded_in_half(), 40.0, (0.2, 0.1)),
        **{f"jittered {s}": jittered(s) for s in range(3)},
        **{f"crumpled {s}": crumpled(s) for s in range(2)},
    }
    v = batch(*states.values())  # (E, N, 3)
    mesh = triangle_areas(v, TRIS).sum(1)  # (E,) [m^2] 3-D area now
    for height_aware in (True, False):
        c = cov(v, height_aware=height_aware)  # (E,)
        err = raster_error_bound(v, TRIS, height_aware=height_aware)  # (E,) [m^2]
        bound = (mesh + err) / AREA
        for name, ci, bi in zip(states, c.tolist(), bound.tolist(), strict=True):
            assert ci <= bi, f"{name} (height_aware={height_aware}): coverage {ci:.4f} > bound {bi:.4f}"
    # the stretched sheets really exceed 1, by their stretch: the bound is tight where nothing overlaps
    err = raster_error_bound(v, TRIS) / AREA
    proj = triangle_areas(v, TRIS, projected=True).sum(1) / AREA
    c = cov(v)
    for i in range(4):
        assert abs(c[i] - proj[i]) <= err[i], list(states)[i]
    assert c[2] > 1.3 and c[3] > 1.05
    assert (err[:4] < 0.03).all()  # ~ cell x perimeter / area: a bound that means something


def test_raster_error_bound_counts_folds_and_band_cuts():
    """The outline of a fold includes its crease; a band cut adds the cut line."""
    flat, folded = batch(flat_grid()), batch(folded_in_half())
    cell = CoverageCfg.cell
    perimeter = 2 * (L + W)
    e_flat = raster_error_bound(flat, TRIS).item()
    n_edges = 2 * (ROWS - 1 + COLS - 1)
    assert e_flat == pytest.approx(cell * perimeter + 3 * cell**2 * n_edges, rel=1e-9)
    # folded in half: both layers' outer edges (row 0, last row: 2 W), four half sides (2 L), the crease (W)
    e_fold = raster_error_bound(folded, TRIS).item()
    n_fold = 3 * (COLS - 1) + 4 * (ROWS - 1) // 2
    assert e_fold == pytest.approx(cell * (2 * L + 3 * W) + 3 * cell**2 * n_fold, rel=1e-9)
    lifted = flat_grid()
    lifted[ROWS // 2 :, :, 2] = 0.05  # the far half off the ground: height-aware outline cut at the band
    assert raster_error_bound(batch(lifted), TRIS).item() < e_flat
    assert raster_error_bound(batch(lifted), TRIS, height_aware=False).item() == pytest.approx(e_flat)


def test_empty_and_degenerate():
    v = torch.zeros(2, ROWS * COLS, 3, dtype=torch.float64)  # everything at one point: zero area
    assert torch.equal(covered_area(v, TRIS), torch.zeros(2, dtype=torch.float64))
    assert torch.equal(overlap_ratio(v, TRIS), torch.ones(2, dtype=torch.float64))
    assert torch.equal(flipped_fraction(v, TRIS), torch.zeros(2, dtype=torch.float64))


def test_bad_input_errors():
    v = batch(flat_grid())
    with pytest.raises(ValueError, match="nominal_area"):
        coverage(v, TRIS, torch.tensor([AREA, AREA]))
    with pytest.raises(ValueError, match="nominal_area"):
        coverage(v, TRIS, torch.tensor([0.0]))
    with pytest.raises(ValueError, match="vertices"):
        coverage(v[0], TRIS, torch.tensor([AREA]))
    with pytest.raises(ValueError, match="triangles"):
        coverage(v, TRIS + ROWS * COLS, torch.tensor([AREA]))
    with pytest.raises(ValueError, match=r"coverage\.cell"):
        coverage(v, TRIS, torch.tensor([AREA]), cell=0.01)
    with pytest.raises(ValueError, match=r"coverage\.max_extent"):
        coverage(v, TRIS, torch.tensor([AREA]), cell=0.0005, max_extent=50.0)
    with pytest.raises(ValueError, match=r"coverage\.ground_band"):
        coverage(v, TRIS, torch.tensor([AREA]), ground_band=0.0)


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu():
    v = batch(moved(flat_grid(), 17.0, (0.3, 0.1)), folded_in_half(), flat_grid())
    for height_aware in (True, False):
        c_cpu = covered_area(v, TRIS, height_aware=height_aware)
        c_gpu = covered_area(v.cuda(), TRIS.cuda(), height_aware=height_aware)
        assert torch.equal(c_cpu, c_gpu.cpu())

"""Top-down cloth coverage by rasterising triangles, and the overlap ratio (the same raster, height ignored).

Coverage is the union area of the cloth's triangles seen from above, divided by the flat cloth's nominal
area W x L. The union comes from rasterising every counted triangle onto a per-env occupancy grid whose
origin and extent follow that env's cloth (its bounding box), so nothing is clipped wherever the cloth
lands; a cell counts when its centre lies inside (or on the edge of) any counted triangle.

- Height-aware (default, what we optimise and report): only triangles whose three vertices are all
  within ``ground_band`` of the ground (z <= band) count, i.e. cloth that lies on the table.
- Projected (``height_aware=False``): height ignored, the FlingBot/SoftGym kind, for peers.

Rasterisation error: only cells the union's outline passes through can be mis-counted, one cell area
each; ``raster_error_bound`` turns that into a bound from the outline (the mesh's perimeter, plus fold
creases and band cuts) and the cell size. Since the union of the projected triangles is no larger than
the mesh's own 3-D area, coverage <= mesh area / (W x L) + raster error / (W x L): it exceeds 1 only by
the cloth's stretch and the raster.

Implementation: one Warp thread per (env, triangle) fills its covered cells row by row (an exact
scanline interval per cell row, not a per-cell test), then one thread per (env, grid row) counts.
Degenerate triangles (the zero-area padding rows of ``sim.base.collapse_padding``) and triangles with
non-finite vertices are skipped, so they contribute nothing. Works on cpu and cuda tensors.
"""

from __future__ import annotations

import torch
import warp as wp

from clothfling.config import ConfigError, CoverageCfg, check_range
from clothfling.task.mesh import check_mesh, triangle_areas

__all__ = [
    "covered_area",
    "coverage",
    "overlap_ratio",
    "projected_coverage_and_overlap",
    "raster_error_bound",
]

_DEGENERATE = 1e-12
"""Twice the projected area [m^2] below which a triangle is treated as degenerate (a 35 mm cell has ~1e-3)."""
_SURE_CROSS = 1e-7
"""[m^2] Twice the projected area above which the float32 raster surely draws a triangle with the winding
float64 finds: float32 coordinates of a ~1 m scene err by ~1e-7 m, so a 35 mm edge pair's cross by ~1e-8."""
_EDGE_TOL = 1e-7
"""[m] Slack on every edge so that cell centres on a shared edge are never lost to round-off."""
_MAX_CELLS_PER_CHUNK = 1 << 28
_MAX_CELLS_PER_AXIS = 1 << 14
"""Per env and axis, so one env's grid (<= 2^28 cells) keeps int32 cell offsets safe."""
"""Occupancy cells (bytes) rasterised at once; envs are processed in chunks above this."""


@wp.func
def _edge_slope(p: wp.vec2, q: wp.vec2) -> wp.vec2:
    """(dx/dy, side) of edge p -> q: side +1 bounds x from above, -1 from below, 0 horizontal (skip)."""
    ey = q[1] - p[1]
    if ey > 0.0:
        return wp.vec2((q[0] - p[0]) / ey, 1.0)
    if ey < 0.0:
        return wp.vec2((q[0] - p[0]) / ey, -1.0)
    return wp.vec2(0.0, 0.0)


@wp.func
def _clip(lr: wp.vec2, p: wp.vec2, ms: wp.vec2, yc: float) -> wp.vec2:
    """Intersect the row interval lr = (x_left, x_right) with the inside of one CCW edge at height yc.

    Horizontal edges need no clip: they lie on the triangle's y bounds, which the row range respects.
    """
    x = p[0] + ms[0] * (yc - p[1])
    if ms[1] > 0.0:
        return wp.vec2(lr[0], wp.min(lr[1], x + _EDGE_TOL))
    if ms[1] < 0.0:
        return wp.vec2(wp.max(lr[0], x - _EDGE_TOL), lr[1])
    return lr


@wp.kernel
def _raster_kernel(
    verts: wp.array2d(dtype=wp.vec3),  # (E, N) [m] world
    tris: wp.array2d(dtype=wp.int32),  # (F, 3)
    origin: wp.array(dtype=wp.vec2),  # (E,) [m] grid corner (bbox min)
    nx: wp.array(dtype=wp.int32),  # (E,) cells along x (row stride, a multiple of 8)
    ny: wp.array(dtype=wp.int32),  # (E,) cells along y
    offset: wp.array(dtype=wp.int32),  # (E,) first cell of each env in ``grid``
    cell: float,
    band: float,
    height_aware: int,
    grid: wp.array(dtype=wp.uint8),  # (sum nx*ny,) occupancy
):
    e, f = wp.tid()
    a = verts[e, tris[f, 0]]
    b = verts[e, tris[f, 1]]
    c = verts[e, tris[f, 2]]
    if not (wp.isfinite(a) and wp.isfinite(b) and wp.isfinite(c)):
        return
    if height_aware != 0 and (a[2] > band or b[2] > band or c[2] > band):
        return
    o = origin[e]
    p0 = wp.vec2(a[0] - o[0], a[1] - o[1])
    p1 = wp.vec2(b[0] - o[0], b[1] - o[1])
    p2 = wp.vec2(c[0] - o[0], c[1] - o[1])
    cross = (p1[0] - p0[0]) * (p2[1] - p0[1]) - (p1[1] - p0[1]) * (p2[0] - p0[0])
    if wp.abs(cross) <= _DEGENERATE:
        return
    if cross < 0.0:  # make counter-clockwise: inside = left of every edge
        tmp = p1
        p1 = p2
        p2 = tmp
    m01 = _edge_slope(p0, p1)
    m12 = _edge_slope(p1, p2)
    m20 = _edge_slope(p2, p0)
    bounds = wp.vec2(
        wp.min(p0[0], wp.min(p1[0], p2[0])) - _EDGE_TOL, wp.max(p0[0], wp.max(p1[0], p2[0])) + _EDGE_TOL
    )
    ylo = wp.min(p0[1], wp.min(p1[1], p2[1])) - _EDGE_TOL
    yhi = wp.max(p0[1], wp.max(p1[1], p2[1])) + _EDGE_TOL
    w = nx[e]
    j0 = wp.max(int(wp.ceil(ylo / cell - 0.5)), 0)
    j1 = wp.min(int(wp.floor(yhi / cell - 0.5)), ny[e] - 1)
    base = offset[e]
    for j in range(j0, j1 + 1):
        yc = (float(j) + 0.5) * cell
        lr = _clip(_clip(_clip(bounds, p0, m01, yc), p1, m12, yc), p2, m20, yc)
        i0 = wp.max(int(wp.ceil(lr[0] / cell - 0.5)), 0)
        i1 = wp.min(int(wp.floor(lr[1] / cell - 0.5)), w - 1)
        row = base + j * w
        for i in range(i0, i1 + 1):
            grid[row + i] = wp.uint8(1)


@wp.kernel
def _count_kernel(
    nx: wp.array(dtype=wp.int32),  # (E,) row stride in cells, a multiple of 8
    ny: wp.array(dtype=wp.int32),  # (E,)
    offset: wp.array(dtype=wp.int32),  # (E,) multiples of 8
    words: wp.array(dtype=wp.uint64),  # (sum nx*ny / 8,) the occupancy grid read 8 cells at a time
    count: wp.array(dtype=wp.int32),  # (E,) occupied cells, accumulated
):
    e, j = wp.tid()
    if j >= ny[e]:
        return
    n = nx[e] / 8
    start = (offset[e] + j * nx[e]) / 8
    s = wp.uint64(0)
    for i in range(n):
        # every byte is 0 or 1, so multiplying by 0x0101..01 sums the 8 bytes into the top byte
        s += (words[start + i] * wp.uint64(0x0101010101010101)) >> wp.uint64(56)
    if s > wp.uint64(0):
        wp.atomic_add(count, e, wp.int32(s))


def _grid_layout(
    xy: torch.Tensor, valid: torch.Tensor, cell: float, max_extent: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-env grid origin (E, 2) [m] and size (E,) nx, ny from the bbox of the valid vertices.

    nx is rounded up to a multiple of 8; the extra cells lie outside the cloth and stay empty.

    Extents are capped at ``max_extent`` so a diverged env cannot allocate an unbounded grid.
    """
    inf = torch.tensor(float("inf"), device=xy.device, dtype=xy.dtype)
    lo = torch.where(valid.unsqueeze(2), xy, inf).amin(dim=1)  # (E, 2) [m]
    hi = torch.where(valid.unsqueeze(2), xy, -inf).amax(dim=1)  # (E, 2) [m]
    any_valid = valid.any(dim=1)  # (E,)
    lo = torch.where(any_valid.unsqueeze(1), lo, torch.zeros_like(lo))
    ext = torch.where(any_valid.unsqueeze(1), (hi - lo).clamp(0.0, max_extent), torch.zeros_like(lo))
    n = (torch.floor(ext.double() / cell) + 1).to(torch.int32)  # (E, 2)
    n = torch.where(any_valid.unsqueeze(1), n, torch.zeros_like(n))
    nx = (n[:, 0] + 7) // 8 * 8  # (E,) padded so each row is whole 8-byte words for the counter
    return lo.contiguous(), nx.contiguous(), n[:, 1].contiguous()


def _wp_stream(device: torch.device):
    """Launch on torch's current CUDA stream so no extra synchronisation is needed."""
    return wp.stream_from_torch(device) if device.type == "cuda" else None


def _occupied_cells(
    verts: torch.Tensor,  # (E, N, 3) float32 [m]
    tris: torch.Tensor,  # (F, 3) int32
    origin: torch.Tensor,  # (E, 2) [m]
    nx: torch.Tensor,  # (E,) int32
    ny: torch.Tensor,  # (E,) int32
    cell: float,
    band: float,
    height_aware: bool,
) -> torch.Tensor:
    """(E,) int32 occupied cells of one chunk of envs."""
    e = verts.shape[0]
    cells = nx.long() * ny.long()  # (E,)
    offset = (torch.cumsum(cells, 0) - cells).to(torch.int32)  # (E,)
    total = int(cells.sum())
    count = torch.zeros(e, dtype=torch.int32, device=verts.device)  # (E,)
    if total == 0 or tris.shape[0] == 0:
        return count
    grid = torch.zeros(total, dtype=torch.uint8, device=verts.device)  # (sum nx*ny,)
    wp.init()  # idempotent; Warp needs it before device lookups
    device = wp.device_from_torch(verts.device)
    stream = _wp_stream(verts.device)
    wv = wp.from_torch(verts, dtype=wp.vec3)
    wt = wp.from_torch(tris)
    wo = wp.from_torch(origin, dtype=wp.vec2)
    wnx, wny, woff = wp.from_torch(nx), wp.from_torch(ny), wp.from_torch(offset)
    wg, wc = wp.from_torch(grid), wp.from_torch(count)
    words = wp.array(ptr=grid.data_ptr(), dtype=wp.uint64, shape=(total // 8,), device=device)
    inputs = [wv, wt, wo, wnx, wny, woff, float(cell), float(band), int(height_aware), wg]
    wp.launch(_raster_kernel, dim=(e, tris.shape[0]), inputs=inputs, device=device, stream=stream)
    ny_max = int(ny.max())
    wp.launch(
        _count_kernel, dim=(e, ny_max), inputs=[wnx, wny, woff, words, wc], device=device, stream=stream
    )
    return count


def covered_area(
    vertices: torch.Tensor,
    triangles: torch.Tensor,
    *,
    height_aware: bool = True,
    cell: float = CoverageCfg.cell,
    ground_band: float = CoverageCfg.ground_band,
    max_extent: float = CoverageCfg.max_extent,
) -> torch.Tensor:
    """(E,) [m^2] top-down union area of the counted triangles.

    vertices (E, N, 3) [m] world (ground z = 0); triangles (F, 3) int local indices shared by all envs.
    """
    check_range("coverage.cell", cell, 0.0005, 0.005)
    check_range("coverage.ground_band", ground_band, 0.0, 0.2, lo_open=True)
    check_range("coverage.max_extent", max_extent, 0.1, 100.0)
    if max_extent / cell > _MAX_CELLS_PER_AXIS:
        raise ConfigError(
            f"coverage.max_extent = {max_extent:g} at cell = {cell:g} gives over {_MAX_CELLS_PER_AXIS} cells "
            f"per axis; allowed max_extent <= {_MAX_CELLS_PER_AXIS * cell:g} m"
        )
    check_mesh(vertices, triangles)
    verts = vertices.detach().to(torch.float32).contiguous()  # (E, N, 3) [m] world
    tris = triangles.to(device=verts.device, dtype=torch.int32).contiguous()  # (F, 3)
    used = torch.zeros(verts.shape[1], dtype=torch.bool, device=verts.device)  # (N,) in some triangle
    used[tris.reshape(-1).long()] = True
    valid = torch.isfinite(verts).all(dim=2) & used.unsqueeze(0)  # (E, N)
    if height_aware:
        valid &= verts[..., 2] <= ground_band
    origin, nx, ny = _grid_layout(verts[..., :2], valid, cell, max_extent)  # (E, 2), (E,), (E,)
    cells = nx.long() * ny.long()  # (E,)
    chunk_id = (torch.cumsum(cells, 0) - cells) // _MAX_CELLS_PER_CHUNK  # (E,) envs grouped by memory
    count = torch.zeros(verts.shape[0], dtype=torch.int64, device=verts.device)  # (E,)
    for cid in torch.unique(chunk_id).tolist():
        idx = torch.nonzero(chunk_id == cid).squeeze(1)  # (E_c,) contiguous env range
        sl = slice(int(idx[0]), int(idx[-1]) + 1)
        count[sl] = _occupied_cells(
            verts[sl].contiguous(), tris, origin[sl], nx[sl], ny[sl], cell, ground_band, height_aware
        ).long()
    return count.to(torch.float64 if vertices.dtype == torch.float64 else torch.float32) * cell**2


def coverage(
    vertices: torch.Tensor,
    triangles: torch.Tensor,
    nominal_area: torch.Tensor,
    *,
    height_aware: bool = True,
    cell: float = CoverageCfg.cell,
    ground_band: float = CoverageCfg.ground_band,
    max_extent: float = CoverageCfg.max_extent,
) -> torch.Tensor:
    """(E,) covered fraction: top-down union area / nominal (flat) area W x L, in [0, 1] up to raster error.

    vertices (E, N, 3) [m] world, ground at z = 0; triangles (F, 3) int; nominal_area (E,) [m^2] > 0.
    ``height_aware`` counts only cloth on the ground (all vertices z <= ``ground_band``); False gives the
    projected (FlingBot/SoftGym) coverage. Never clipped: it exceeds 1 only by the cloth's stretch (its
    mesh area over W x L) and the raster error (``raster_error_bound``).
    """
    check_mesh(vertices, triangles)
    nominal_area = _checked_area(nominal_area, vertices)
    area = covered_area(
        vertices,
        triangles,
        height_aware=height_aware,
        cell=cell,
        ground_band=ground_band,
        max_extent=max_extent,
    )  # (E,) [m^2]
    return area / nominal_area.to(area.dtype)


def _checked_area(nominal_area: torch.Tensor, vertices: torch.Tensor) -> torch.Tensor:
    """nominal_area as an (E,) tensor on the vertices' device, with clear errors for bad shapes or values."""
    nominal_area = torch.as_tensor(nominal_area, device=vertices.device)
    if nominal_area.shape != (vertices.shape[0],):
        raise ValueError(
            f"nominal_area must be (E,) = ({vertices.shape[0]},) [m^2]; got {tuple(nominal_area.shape)}"
        )
    if not bool((torch.isfinite(nominal_area) & (nominal_area > 0)).all()):
        raise ValueError("nominal_area must be finite and > 0 [m^2] for every env")
    return nominal_area


def overlap_ratio(
    vertices: torch.Tensor,
    triangles: torch.Tensor,
    *,
    cell: float = CoverageCfg.cell,
    max_extent: float = CoverageCfg.max_extent,
) -> torch.Tensor:
    """(E,) sum of projected triangle areas / their top-down union area: 1 = no overlap, 2 = folded once.

    Height ignored. An env whose projection has no area gives 1. Raster error as for coverage.
    """
    union = covered_area(vertices, triangles, height_aware=False, cell=cell, max_extent=max_extent)  # (E,)
    return _overlap(vertices, triangles, union)


def projected_coverage_and_overlap(
    vertices: torch.Tensor,
    triangles: torch.Tensor,
    nominal_area: torch.Tensor,
    *,
    cell: float = CoverageCfg.cell,
    max_extent: float = CoverageCfg.max_extent,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(E,) ``coverage(..., height_aware=False)`` and ``overlap_ratio`` at one cell size from one raster:
    both divide the same projected union (the env's terminal needs both)."""
    check_mesh(vertices, triangles)
    nominal_area = _checked_area(nominal_area, vertices)
    union = covered_area(vertices, triangles, height_aware=False, cell=cell, max_extent=max_extent)  # (E,)
    return union / nominal_area.to(union.dtype), _overlap(vertices, triangles, union)


def _overlap(vertices: torch.Tensor, triangles: torch.Tensor, union: torch.Tensor) -> torch.Tensor:
    """(E,) summed projected triangle areas / union (E,) [m^2], 1 where the union has no area."""
    summed = triangle_areas(vertices, triangles, projected=True).sum(dim=1)  # (E,) [m^2]
    union = union.to(summed.dtype)
    return torch.where(union > 0, summed / union.clamp_min(1e-30), torch.ones_like(summed))


def _edges(triangles: torch.Tensor, n: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Unique undirected edges (K, 2) of triangles (F, 3) and the edge of each half-edge (3F,).

    Half-edge h is edge (h // F) of triangle h % F: v0-v1, v1-v2, v2-v0.
    """
    t = triangles.long()
    a = torch.cat([t[:, 0], t[:, 1], t[:, 2]])  # (3F,)
    b = torch.cat([t[:, 1], t[:, 2], t[:, 0]])  # (3F,)
    keys, edge_of = torch.unique(torch.minimum(a, b) * n + torch.maximum(a, b), return_inverse=True)
    return torch.stack([keys // n, keys % n], 1), edge_of


def raster_error_bound(
    vertices: torch.Tensor,
    triangles: torch.Tensor,
    *,
    height_aware: bool = True,
    cell: float = CoverageCfg.cell,
    ground_band: float = CoverageCfg.ground_band,
) -> torch.Tensor:
    """(E,) [m^2] bound on |``covered_area`` - the exact top-down union area U of the counted triangles|.

    Why it holds. A cell is counted iff its centre lies in U (plus a 1e-7 m slack). A cell whose interior
    misses U's outline lies wholly inside or outside U and is counted exactly; any other cell errs by at
    most one cell area c^2. The outline lies on the projected *outline edges*: edges of counted triangles
    with no counted triangle across them (the mesh's perimeter and where the ground band cuts it), or
    whose neighbour projects with the opposite winding (a fold's crease, both triangles on one side).
    Across any other edge the two triangles lie on opposite sides and cover it. Triangles the raster may
    skip (near-degenerate) give outline to all their edges. A segment with extents dx, dy passes through
    the interiors of at most 1 + ceil(dx / c) + ceil(dy / c) <= 3 + (dx + dy) / c cells, so the error is
    <= sum over outline edges of c (|dx| + |dy|) + 3 c^2. For a flat sheet that is ~c x its perimeter.

    vertices (E, N, 3) [m] world, triangles (F, 3) as for ``covered_area``.
    """
    check_mesh(vertices, triangles)
    v = vertices.detach().double()  # (E, N, 3) [m]
    tri = triangles.to(device=v.device).long()  # (F, 3)
    edges, edge_of = _edges(tri, v.shape[1])  # (K, 2), (3F,)
    p = v[:, tri]  # (E, F, 3, 3)
    d1, d2 = p[:, :, 1, :2] - p[:, :, 0, :2], p[:, :, 2, :2] - p[:, :, 0, :2]  # (E, F, 2)
    cross = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]  # (E, F) [m^2] twice the signed area
    cand = torch.isfinite(p).all(-1).all(-1)  # (E, F) may be drawn
    if height_aware:
        cand &= (p[..., 2] <= ground_band).all(-1)
    solid = cand & (cross.abs() > _SURE_CROSS)  # (E, F) surely drawn by the raster, with a sure winding
    e, k = v.shape[0], edges.shape[0]

    def per_edge(x: torch.Tensor) -> torch.Tensor:  # (E, F) -> (E, K) summed over the edge's half-edges
        return torch.zeros(e, k, dtype=x.dtype, device=v.device).index_add_(1, edge_of, x.repeat(1, 3))

    n_cand = per_edge(cand.double())  # (E, K)
    n_solid = per_edge(solid.double())
    winding = per_edge(torch.where(solid, cross.sign(), 0.0))  # (E, K) +-2 when both sides agree
    inner = (n_cand == 2) & (n_solid == 2) & (winding.abs() == 2)
    outline = (n_cand > 0) & ~inner  # (E, K)
    ext = (v[:, edges[:, 0], :2] - v[:, edges[:, 1], :2]).abs().sum(-1)  # (E, K) [m] |dx| + |dy|
    ext = torch.nan_to_num(ext, nan=0.0, posinf=0.0)
    cells = torch.where(ext > 0, ext / cell + 3.0, 0.0)  # (E, K) a zero-length edge draws nothing
    return (outline.double() * cells).sum(1) * cell**2

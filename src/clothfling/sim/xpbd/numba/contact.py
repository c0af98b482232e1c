"""numba pair search of the CPU cloth path: ``xpbd.contact.candidates_kernel``, per env, once per frame.

It reproduces the Warp kernel exactly, candidate order included (the projection, ``push``, is
Gauss-Seidel, so the order of the pairs changes the result): Warp's 32^3 hash grid of cell centres,
each cell's points in ascending index, the query visiting cells x fastest, then y, then z. Where the
queried box fits in 32 cells per axis (always, short of a blown-up cloth) a dense table over that box
gives the same buckets (``find_pairs``); otherwise it walks Warp's table (``find_pairs_hashed``, its
32^3 ranges stamped per search instead of cleared). Pairs differ per env, so these loops run one env
(lane) at a time.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from clothfling.sim import formulas
from clothfling.sim.xpbd.numba.kernels import EPS_AREA, F0, F1, JIT

query_radius = njit(inline="always", **JIT)(formulas.query_radius)
"""``formulas.query_radius`` itself, compiled: the pair search's radius around a particle [m]."""

GRID_DIM = 32
"""Hash-grid cells per axis, as ``XpbdCloth``'s ``wp.HashGrid(32, 32, 32)``."""
INT_MAX = 2147483647
INSIDE_SEARCH = np.float32(-0.1)
BARY_EPS = np.float32(1.0e-20)
QUARTER, EDGE_MIN2 = np.float32(0.25), np.float32(1.0e-6)
BOUND_SLACK, BOUND_REACH = np.float32(1.01), np.float32(1.35)
"""``reach_bound``'s conditioning limits (den >= d00 d11 / 4, edges >= 1 mm) and slack factors."""


@njit(inline="always", **JIT)
def cell_coord(v):
    """Warp's ``hash_grid_cell_coord``: floor to int, saturating, NaN -> 0."""
    c = np.floor(v)
    if c >= np.float32(2147483648.0):
        return INT_MAX - 1
    if c >= np.float32(-2147483648.0):
        return int(c)
    if c < np.float32(-2147483648.0):
        return -INT_MAX - 1
    return 0


@njit(inline="always", **JIT)
def cell_hash(cx, cy, cz):
    """Physical cell of virtual cell (cx, cy, cz): non-negative modulo per axis (a mask, as GRID_DIM
    is a power of two), z-major."""
    m = GRID_DIM - 1
    return (cz & m) * (GRID_DIM * GRID_DIM) + (cy & m) * GRID_DIM + (cx & m)


@njit(inline="always", **JIT)
def query_end(start, end):
    """Warp's ``hash_grid_query_end``: visit each physical cell of an axis at most once."""
    return start + (GRID_DIM - 1) if end - start >= GRID_DIM else end


@njit(inline="always", **JIT)
def tri_of(cell, cols, t):
    """Local vertex ids of triangle t (0/1) of grid cell ``cell`` (its i00), as ``grid_triangles``."""
    if t == 0:
        return cell, cell + cols, cell + cols + 1
    return cell, cell + cols + 1, cell + 1


@njit(inline="always", **JIT)
def centre_coord(x, a, i, lan, cols, inv):
    """Virtual cell coordinate along axis ``a`` of the centre of cell i00 = ``i`` (``centres_kernel``)."""
    s = ((x[a, i, lan] + x[a, i + 1, lan]) + x[a, i + cols, lan]) + x[a, i + cols + 1, lan]
    return cell_coord((np.float32(0.25) * s) * inv)


@njit(**JIT)
def build_table(x, lan, rows, cols, inv, keys, order, grid_rc, stamp, start, count, cur):
    """Bucket lane ``lan``'s cell centres by hash, each bucket in ascending cell index (Warp's order).

    x (3, N, LANES) [m]; keys, order (N,) scratch; grid_rc (2, N) the row and column of each
    ``order`` entry (no division per candidate); stamp, start, count (32^3,). A counting sort
    (no clearing, no allocation): the first pass counts and stamps ``cur``, the second places the
    cells and stamps ``cur + 1``, the mark ``find_pairs`` looks for.
    """
    m = 0
    for r in range(rows - 1):
        for c in range(cols - 1):
            i = r * cols + c
            h = cell_hash(
                centre_coord(x, 0, i, lan, cols, inv),
                centre_coord(x, 1, i, lan, cols, inv),
                centre_coord(x, 2, i, lan, cols, inv),
            )
            keys[m] = h
            if stamp[h] != cur:
                stamp[h], count[h] = cur, 0
            count[h] += 1
            m += 1
    offset = 0
    for q in range(m):
        h = keys[q]
        if stamp[h] == cur:
            stamp[h], start[h] = cur + 1, offset
            offset += count[h]
            count[h] = 0
        r, c = q // (cols - 1), q % (cols - 1)
        slot = start[h] + count[h]
        order[slot], grid_rc[0, slot], grid_rc[1, slot] = r * cols + c, r, c
        count[h] += 1


@njit(inline="always", **JIT)
def tri_terms(x, lan, ia, ib, ic, row, o):
    """row[o:o + 14]: the candidate test's terms of triangle (ia, ib, ic) of lane ``lan``: unit
    normal, the edges b - a and c - a, their dot products d00, d01, d11, den (``_barycentric``) and
    1 if the normal is valid. Warp recomputes them for every (particle, triangle) candidate with the
    same float32 operations, so reading them back gives the same bits at a quarter of the cost."""
    e0, e1, e2 = (x[0, ib, lan] - x[0, ia, lan], x[1, ib, lan] - x[1, ia, lan], x[2, ib, lan] - x[2, ia, lan])
    g0, g1, g2 = (x[0, ic, lan] - x[0, ia, lan], x[1, ic, lan] - x[1, ia, lan], x[2, ic, lan] - x[2, ia, lan])
    n0, n1, n2 = e1 * g2 - e2 * g1, e2 * g0 - e0 * g2, e0 * g1 - e1 * g0
    n_len = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    row[o], row[o + 1], row[o + 2] = n0 / n_len, n1 / n_len, n2 / n_len
    row[o + 3], row[o + 4], row[o + 5], row[o + 6], row[o + 7], row[o + 8] = e0, e1, e2, g0, g1, g2
    d00 = e0 * e0 + e1 * e1 + e2 * e2
    d01 = e0 * g0 + e1 * g1 + e2 * g2
    d11 = g0 * g0 + g1 * g1 + g2 * g2
    row[o + 9], row[o + 10], row[o + 11], row[o + 12] = d00, d01, d11, d00 * d11 - d01 * d01
    row[o + 13] = F1 if n_len > EPS_AREA else F0


@njit(**JIT)
def triangle_table(x, lan, rows, cols, tri):
    """``tri_terms`` of lane ``lan``'s triangles, tri (2, N, 16) per (triangle of the cell, cell i00)."""
    for r in range(rows - 1):
        for c in range(cols - 1):
            cell = r * cols + c
            for t in range(2):
                ia, ib, ic = tri_of(cell, cols, t)
                tri_terms(x, lan, ia, ib, ic, tri[t, cell], 0)


@njit(inline="always", **JIT)
def accepts(row, o, q0, q1, q2, reach):
    """Warp's candidate test of p = a + q against one triangle's ``tri_terms`` at row[o:].

    Returns (accepted, signed distance to the plane [m]). The plane test goes first and skips the
    two divisions when it fails (most candidates of a flat cloth); the verdict is the same.
    """
    hh = q0 * row[o] + q1 * row[o + 1] + q2 * row[o + 2]
    if not abs(hh) < reach:
        return False, hh
    d20 = q0 * row[o + 3] + q1 * row[o + 4] + q2 * row[o + 5]
    d21 = q0 * row[o + 6] + q1 * row[o + 7] + q2 * row[o + 8]
    d00, d01, d11, den = row[o + 9], row[o + 10], row[o + 11], row[o + 12]
    if den < BARY_EPS:
        return False, hh
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    u = F1 - v - w
    return u > INSIDE_SEARCH and v > INSIDE_SEARCH and w > INSIDE_SEARCH, hh


@njit(inline="always", **JIT)
def keep_pair(pp, ptri, pside, m, lost, base, k, lj, cols, t, hh):
    """Store pair (particle k, triangle t of cell lj, the side of hh) in slot m of pp (cap,), ptri
    (cap, 3), pside (cap,), or count it lost once they are full: the new (m, lost). Both searches keep
    their pairs through it, so their lists stay identical to Warp's."""
    if m < pp.shape[0]:
        ia, ib, ic = tri_of(lj, cols, t)
        pp[m] = base + k
        ptri[m, 0], ptri[m, 1], ptri[m, 2] = base + ia, base + ib, base + ic
        pside[m] = F1 if hh >= F0 else -F1
        return m + 1, lost
    return m, lost + 1


@njit(**JIT)
def find_pairs_hashed(x, lan, base, rows, cols, dx, dy, reach, inv, pp, ptri, pside, tab, cur):
    """``find_pairs`` through Warp's 32^3 hash table itself: for query boxes wider than 32 cells."""
    keys, order, grid_rc, stamp, start, count, tri = tab[:7]
    build_table(x, lan, rows, cols, inv, keys, order, grid_rc, stamp, start, count, cur)
    triangle_table(x, lan, rows, cols, tri)
    radius = query_radius(reach, dx, dy)
    m, lost = 0, 0
    for k in range(rows * cols):
        p0, p1, p2 = x[0, k, lan], x[1, k, lan], x[2, k, lan]
        r = k // cols
        c = k - r * cols
        xs, ys, zs = (
            cell_coord((p0 - radius) * inv),
            cell_coord((p1 - radius) * inv),
            cell_coord((p2 - radius) * inv),
        )
        xe = query_end(xs, cell_coord((p0 + radius) * inv))
        ye = query_end(ys, cell_coord((p1 + radius) * inv))
        ze = query_end(zs, cell_coord((p2 + radius) * inv))
        for qz in range(zs, ze + 1):
            for qy in range(ys, ye + 1):
                for qx in range(xs, xe + 1):
                    h = cell_hash(qx, qy, qz)
                    if stamp[h] != cur + 1:
                        continue
                    for q in range(start[h], start[h] + count[h]):
                        lj = order[q]
                        if abs(grid_rc[0, q] - r) <= 2 and abs(grid_rc[1, q] - c) <= 2:
                            continue
                        q0, q1, q2 = p0 - x[0, lj, lan], p1 - x[1, lj, lan], p2 - x[2, lj, lan]
                        for t in range(2):
                            row = tri[t, lj]
                            if row[13] == F0:
                                continue
                            ok, hh = accepts(row, 0, q0, q1, q2, reach)
                            if ok:
                                m, lost = keep_pair(pp, ptri, pside, m, lost, base, k, lj, cols, t, hh)
    return m, lost


@njit(**JIT)
def query_box(x, lan, rows, cols, radius, inv, cells, box):
    """Virtual cells of lane ``lan``'s cell centres, cells (3, N) in build order, and the box
    box (2, 3) = (lowest, highest) cell per axis that holds them and every particle's query range."""
    for a in range(3):
        box[0, a], box[1, a] = INT_MAX, -INT_MAX - 1
    for k in range(rows * cols):
        for a in range(3):
            box[0, a] = min(box[0, a], cell_coord((x[a, k, lan] - radius) * inv))
            box[1, a] = max(box[1, a], cell_coord((x[a, k, lan] + radius) * inv))
    m = 0
    for r in range(rows - 1):
        for c in range(cols - 1):
            for a in range(3):
                v = centre_coord(x, a, r * cols + c, lan, cols, inv)
                cells[a, m] = v
                box[0, a], box[1, a] = min(box[0, a], v), max(box[1, a], v)
            m += 1


@njit(inline="always", **JIT)
def reach_bound(row, reach):
    """Squared distance [m^2] from a cell's vertex i00 beyond which ``accepts`` rejects both of its
    triangles, or inf where that is not proven.

    Accepted means u, v, w > -0.1, so the projection a + v e + w g lies within 1.3 max(|e|, |g|) of
    a, and |h| < reach. Computed barycentrics differ from exact ones by ~8 eps |q| / |e| where
    den >= d00 d11 / 4 (angle >= 30 deg): below 1e-3 for |e| >= 1 mm and |q| < 2 m, so the bound
    1.01 (1.35 L + reach), L the longest edge from a, holds with room to spare. Any other triangle
    (sliver, collapsed, NaN: the comparison is false) gets inf and the full test.
    """
    longest = F0
    for o in (0, 14):
        if row[o + 13] != F0:
            d00, d11, den = row[o + 9], row[o + 11], row[o + 12]
            if not (den >= QUARTER * (d00 * d11) and d00 >= EDGE_MIN2 and d11 >= EDGE_MIN2):
                return np.float32(np.inf)
            longest = max(longest, max(d00, d11))
    b = BOUND_SLACK * (BOUND_REACH * np.sqrt(longest) + reach)
    return b * b


@njit(**JIT)
def sort_cells(x, lan, rows, cols, reach, cells, box, keys, grid_rc, first, rec):
    """Counting sort of the cell centres by their box cell, z-major, each cell in ascending index.

    first (>= box cells + 2,): afterwards the centres of box cell k sit at slots first[k] ..
    first[k + 1] - 1, so a query's x-run of cells is one run of slots in Warp's visiting order.
    Per slot: grid_rc (2, N) row and column of the cell, rec (N, 32) its two triangles' ``tri_terms``
    at 0 and 14 and its vertex i00 at 28:31, stored in slot order so that the queries stream them.
    """
    nx, ny = box[1, 0] - box[0, 0] + 1, box[1, 1] - box[0, 1] + 1
    n_cell = nx * ny * (box[1, 2] - box[0, 2] + 1)
    first[: n_cell + 2] = 0
    m = (rows - 1) * (cols - 1)
    for q in range(m):
        key = ((cells[2, q] - box[0, 2]) * ny + (cells[1, q] - box[0, 1])) * nx + (cells[0, q] - box[0, 0])
        keys[q] = key
        first[key + 2] += 1
    for k in range(2, n_cell + 2):
        first[k] += first[k - 1]
    for q in range(m):
        slot = first[keys[q] + 1]
        first[keys[q] + 1] = slot + 1
        r, c = q // (cols - 1), q % (cols - 1)
        grid_rc[0, slot], grid_rc[1, slot] = r, c
        cell = r * cols + c
        row = rec[slot]
        for t in range(2):
            ia, ib, ic = tri_of(cell, cols, t)
            tri_terms(x, lan, ia, ib, ic, row, 14 * t)
        row[28], row[29], row[30] = x[0, cell, lan], x[1, cell, lan], x[2, cell, lan]
        row[31] = reach_bound(row, reach)


@njit(**JIT)
def find_pairs(x, lan, base, rows, cols, dx, dy, reach, inv, pp, ptri, pside, tab, cur):
    """Lane ``lan``'s (particle, triangle, side) pairs within ``reach`` [m], in Warp's order.

    pp (cap,), ptri (cap, 3) particle ids as Warp's (``base`` + local), pside (cap,) +-1;
    tab: (keys, order, grid_rc, stamp, start, count, tri, cells, box, rec) (``backend``); cur: an
    even stamp unique to this search. Returns (pairs kept, pairs dropped for capacity).

    Why a box: when all queried cells fit within 32 per axis (any cloth that has not blown up), no
    two of them share a physical cell of Warp's hash, so bucket h(q) holds exactly the centres in
    virtual cell q, and a dense table over the box (a few hundred cells, cleared per search) replaces
    the 32^3 one; a query's x-run of cells is one slice of it. Wider boxes take Warp's table.
    """
    keys, grid_rc, count, cells, box, rec = tab[0], tab[2], tab[5], tab[7], tab[8], tab[9]
    radius = query_radius(reach, dx, dy)
    query_box(x, lan, rows, cols, radius, inv, cells, box)
    nx, ny, nz = (box[1, 0] - box[0, 0] + 1, box[1, 1] - box[0, 1] + 1, box[1, 2] - box[0, 2] + 1)
    if max(nx, max(ny, nz)) > GRID_DIM or nx * ny * nz + 2 > count.shape[0]:
        return find_pairs_hashed(x, lan, base, rows, cols, dx, dy, reach, inv, pp, ptri, pside, tab, cur)
    sort_cells(x, lan, rows, cols, reach, cells, box, keys, grid_rc, count, rec)
    m, lost = 0, 0
    for k in range(rows * cols):
        p0, p1, p2 = x[0, k, lan], x[1, k, lan], x[2, k, lan]
        r = k // cols
        c = k - r * cols
        xs = cell_coord((p0 - radius) * inv) - box[0, 0]
        ys = cell_coord((p1 - radius) * inv) - box[0, 1]
        zs = cell_coord((p2 - radius) * inv) - box[0, 2]
        xe = cell_coord((p0 + radius) * inv) - box[0, 0]
        ye = cell_coord((p1 + radius) * inv) - box[0, 1]
        ze = cell_coord((p2 + radius) * inv) - box[0, 2]
        for qz in range(zs, ze + 1):
            for qy in range(ys, ye + 1):
                run = (qz * ny + qy) * nx
                for q in range(count[run + xs], count[run + xe + 1]):
                    if abs(grid_rc[0, q] - r) <= 2 and abs(grid_rc[1, q] - c) <= 2:
                        continue
                    row = rec[q]
                    q0, q1, q2 = p0 - row[28], p1 - row[29], p2 - row[30]
                    if q0 * q0 + q1 * q1 + q2 * q2 > row[31]:
                        continue
                    for t in range(2):
                        if row[14 * t + 13] == F0:
                            continue
                        ok, hh = accepts(row, 14 * t, q0, q1, q2, reach)
                        if ok:
                            lj = grid_rc[0, q] * cols + grid_rc[1, q]
                            m, lost = keep_pair(pp, ptri, pside, m, lost, base, k, lj, cols, t, hh)
    return m, lost

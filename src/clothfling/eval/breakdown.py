"""Per-material breakdown of a report: coverage, corner-x and the fling flag in bins of each material field.

The figure ``coverage_vs_material`` shows coverage alone; a researcher asking "where does one material
not carry over?" (issue 38) also wants the place (corner-x) and whether the cloth flew (the fling flag),
side by side for every method on the same cloths. Bins are shared by every method, so a row compares
methods on the same cloths.
"""

from __future__ import annotations

import math

from clothfling.config.material import MATERIAL_FIELDS

_AXES = {
    "areal_density": ("areal density [kg/m²]", False),
    "shear_compliance": ("shear compliance [m/N]", True),
    "bend_compliance": ("bend compliance [m/N]", True),
    "damping": ("damping [1/s]", False),
    "friction": ("ground friction", False),
}
MATERIAL_AXES = tuple((key, *_AXES[key]) for key in MATERIAL_FIELDS)
"""Per-cloth material keys of an eval's rows (``config.material.MATERIAL_FIELDS``): key, label, log bins."""
BINS = 3


def bin_edges(values: list[float], bins: int, log: bool) -> list[float]:
    """``bins + 1`` equal-width (or, with ``log``, equal-ratio) edges spanning ``values``."""
    if bins < 1:
        raise ValueError(f"bins must be >= 1, got {bins}")
    lo, hi = min(values), max(values)
    if log:
        a, z = math.log(lo), math.log(hi)
        return [math.exp(a + (z - a) * b / bins) for b in range(bins + 1)]
    return [lo + (hi - lo) * b / bins for b in range(bins + 1)]


def bin_of(value: float, edges: list[float]) -> int:
    """Index of the bin holding ``value``: [edge_b, edge_b+1), the last bin closed at its top."""
    for b in range(len(edges) - 2):
        if value < edges[b + 1]:
            return b
    return len(edges) - 2


def bin_stats(rows: list[dict]) -> dict:
    """Mean height-aware coverage, raw corner-x and fling-flag share of some per-cloth rows."""
    n = len(rows)
    return {
        "n": n,
        "coverage": sum(r["coverage_height_aware"] for r in rows) / n,
        "corner_x": sum(r["corner_x_raw"] for r in rows) / n,
        "fling": sum(bool(r.get("fling")) for r in rows) / n,
    }


def breakdown(rows_by_method: dict[str, list[dict]], key: str, log: bool, bins: int = BINS) -> list[dict]:
    """One entry per non-empty bin of ``key``: its edges and each method's ``bin_stats``.

    ``rows_by_method``: per method, the per-cloth rows of all its seeds (the same cloths per seed).
    """
    every = [r[key] for rows in rows_by_method.values() for r in rows]
    if not every:
        raise ValueError("rows_by_method has no per-cloth rows")
    edges = bin_edges(every, bins, log)
    binned = {m: [bin_of(r[key], edges) for r in rows] for m, rows in rows_by_method.items()}
    out = []
    for b in range(bins):
        by_method = {
            m: [r for r, i in zip(rows, binned[m], strict=True) if i == b]
            for m, rows in rows_by_method.items()
        }
        stats = {m: bin_stats(sel) for m, sel in by_method.items() if sel}
        if stats:
            out.append({"lo": edges[b], "hi": edges[b + 1], "methods": stats})
    return out


def _edge(x: float) -> str:
    return f"{x:.3g}"


def material_table(rows_by_method: dict[str, list[dict]], key: str, label: str, log: bool) -> str:
    """Markdown: a row per ``key`` bin, a column per method of 'coverage % · corner-x m · fling %'."""
    methods = list(rows_by_method)
    lines = [
        f"| {label} | " + " | ".join(methods) + " |",
        "|---|" + "---|" * len(methods),
    ]
    for entry in breakdown(rows_by_method, key, log):
        cells = []
        for m in methods:
            s = entry["methods"].get(m)
            cells.append(
                "–"
                if s is None
                else f"{s['coverage'] * 100:.1f} % · {s['corner_x']:.3f} m · {s['fling'] * 100:.1f} % "
                f"(n {s['n']})"
            )
        lines.append(f"| {_edge(entry['lo'])}–{_edge(entry['hi'])} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def has_materials(rows_by_method: dict[str, list[dict]]) -> bool:
    """Whether the cloths' materials vary (randomised), so that a breakdown says anything."""
    densities = {r.get("areal_density") for rows in rows_by_method.values() for r in rows}
    return len(densities - {None}) > 1


def material_section(rows_by_method: dict[str, list[dict]]) -> list[str]:
    """REPORT.md's per-material section (empty for fixed materials): one table per material field."""
    if not has_materials(rows_by_method):
        return []
    out = [
        "## By material (all seeds pooled)",
        "Each cell: mean height-aware coverage · mean raw corner-x · share of cloths with the fling flag "
        f"(n: cloths over all seeds). {BINS} bins per field spanning the eval cloths (equal-ratio for "
        "the compliances), the same for every method.",
    ]
    for key, label, log in MATERIAL_AXES:
        out.append(material_table(rows_by_method, key, label, log))
    return out

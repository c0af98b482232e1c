"""The per-material breakdown of a report, checked against bins and means worked out by hand."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from clothfling.eval.breakdown import (
    bin_edges,
    bin_of,
    breakdown,
    has_materials,
    material_section,
    material_table,
)
from clothfling.eval.results import read_results


def row(density: float, cover: float, x: float, fling: bool, shear: float = 5e-3) -> dict:
    """A per-cloth row with the keys the breakdown reads."""
    return {
        "areal_density": density,
        "shear_compliance": shear,
        "bend_compliance": 1.0,
        "damping": 0.2,
        "friction": 0.5,
        "coverage_height_aware": cover,
        "corner_x_raw": x,
        "fling": fling,
    }


def test_edges_are_equal_width_or_equal_ratio():
    assert bin_edges([0.0, 3.0, 1.0], 3, log=False) == pytest.approx([0.0, 1.0, 2.0, 3.0])
    assert bin_edges([1e-3, 1e-1], 2, log=True) == pytest.approx([1e-3, 1e-2, 1e-1])
    with pytest.raises(ValueError, match="bins must be >= 1"):
        bin_edges([1.0, 2.0], 0, log=False)


def test_a_value_on_an_inner_edge_goes_up_and_the_top_stays_in_the_last_bin():
    edges = [0.0, 1.0, 2.0, 3.0]
    assert [bin_of(v, edges) for v in (0.0, 0.99, 1.0, 2.5, 3.0)] == [0, 0, 1, 2, 2]


def test_breakdown_means_per_bin_and_method():
    full = [row(0.1, 0.9, 0.8, True), row(0.1, 0.7, 0.6, False), row(0.4, 1.0, 0.9, True)]
    single = [row(0.1, 0.5, 0.4, False), row(0.4, 0.6, 0.3, False)]
    out = breakdown({"full": full, "single-material": single}, "areal_density", log=False, bins=3)
    # edges 0.1, 0.2, 0.3, 0.4: the middle bin is empty and left out
    assert [(e["lo"], e["hi"]) for e in out] == [pytest.approx((0.1, 0.2)), pytest.approx((0.3, 0.4))]
    light = out[0]["methods"]
    assert light["full"] == pytest.approx({"n": 2, "coverage": 0.8, "corner_x": 0.7, "fling": 0.5})
    assert light["single-material"] == pytest.approx({"n": 1, "coverage": 0.5, "corner_x": 0.4, "fling": 0.0})
    assert out[1]["methods"]["full"]["fling"] == 1.0


def test_table_cells_and_a_method_missing_from_a_bin():
    rows = {
        "full": [row(0.1, 0.9, 0.8, True), row(0.4, 1.0, 0.9, False)],
        "oracle": [row(0.1, 0.95, 0.85, False)],
    }
    text = material_table(rows, "areal_density", "areal density [kg/m²]", log=False)
    lines = text.splitlines()
    assert lines[0] == "| areal density [kg/m²] | full | oracle |"
    assert lines[2] == "| 0.1–0.2 | 90.0 % · 0.800 m · 100.0 % (n 1) | 95.0 % · 0.850 m · 0.0 % (n 1) |"
    assert lines[3] == "| 0.3–0.4 | 100.0 % · 0.900 m · 0.0 % (n 1) | – |"


def test_the_section_is_absent_for_one_material_and_has_a_table_per_field_otherwise():
    fixed = {"full": [row(0.2, 0.9, 0.8, True), row(0.2, 0.8, 0.7, False)]}
    assert not has_materials(fixed) and material_section(fixed) == []
    varied = {"full": [row(0.1, 0.9, 0.8, True, shear=2e-3), row(0.4, 0.8, 0.7, False, shear=1e-2)]}
    section = material_section(varied)
    assert section[0] == "## By material (all seeds pooled)"
    assert len(section) == 2 + 5
    shear = section[3].splitlines()
    assert shear[0].startswith("| shear compliance [m/N] |")
    # equal-ratio bins over 2e-3..1e-2: the middle edge pair is 2e-3 * 5 ** (1/3), 2e-3 * 5 ** (2/3)
    mid = 2e-3 * 5 ** (1 / 3)
    assert shear[2].startswith(f"| 0.002–{mid:.3g} |") and math.isclose(mid, 0.00342, rel_tol=1e-3)


def test_rows_without_cloths_are_refused():
    with pytest.raises(ValueError, match="no per-cloth rows"):
        breakdown({"full": []}, "areal_density", log=False)


SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "material_breakdown.py"
SHIPPED = Path(__file__).resolve().parents[2] / "policies" / "variety-next"


def test_the_script_pools_each_methods_seeds_from_their_stored_evals():
    """Over the shipped lay-down ablation: 3 seeds x 500 cloths per method, and the density table's
    cells are the bins of the pooled rows read straight from each eval.json."""
    folders = sorted(SHIPPED.glob("*-s[0-9]"))
    out = subprocess.run([sys.executable, str(SCRIPT), *map(str, folders)], check=True, capture_output=True)
    text = out.stdout.decode()
    rows = {}
    for d in folders:
        method = d.name.rsplit("-s", 1)[0]
        rows.setdefault(method, []).extend(read_results(d / "eval.json")["per_cloth"])
    assert {len(r) for r in rows.values()} == {1500}
    header = next(line for line in text.splitlines() if line.startswith("| areal density"))
    order = [m.strip() for m in header.strip("|").split("|")[1:]]
    assert sorted(order) == sorted(rows)
    table = material_table({m: rows[m] for m in order}, "areal_density", "areal density [kg/m²]", log=False)
    assert table in text

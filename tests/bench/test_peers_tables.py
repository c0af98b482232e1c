"""The docs' peers and roofline tables are made from their JSON (``bench.peers.tables``), right rows.

Hand-made JSON of the shapes ``clothfling bench --sections peers`` and ``scripts/roofline.py`` write,
so the test needs no engine and no timing. Also checks ``scripts/roofline.py``'s constraint counts
per sweep against the grid's edges enumerated one by one.
"""

from __future__ import annotations

import sys
from pathlib import Path

from clothfling.bench.peers.tables import LABELS, peers_table, roofline_table

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
import roofline  # noqa: E402


def _row(speed: dict, stretch: float, flat: float, cov: float, engine: str | None = None) -> dict:
    settings = {"engine": engine} if engine else {"substeps": 16}
    return {
        "s_per_sim_s_per_env": speed,
        "max_stretch": stretch,
        "landed_flat": flat >= 0.95,
        "flat_fraction": flat,
        "coverage": cov,
        "settings": settings,
    }


def peers_json() -> dict:
    """A bench JSON with a peers section: numba, a slower and stiffer peer, a softer one, a skipped one."""
    rows = {
        "numba": _row({"1": 0.05, "8": 0.04}, 1.02, 1.0, 0.97),
        "mujoco": _row({"1": 0.5, "8": 0.2}, 1.03, 0.9, 0.91, "mujoco 4.0.0"),
        "newton-xpbd": _row({"1": 1.0, "8": 0.8}, 1.01, 1.0, 0.95, "newton 1.8"),
        "genesis": {"skipped": "genesis-world is not installed (optional: pip install -e '.[peers]')"},
    }
    speedup = {
        row: {e: r["s_per_sim_s_per_env"][e] / rows["numba"]["s_per_sim_s_per_env"][e] for e in ("1", "8")}
        for row, r in rows.items()
        if "skipped" not in r
    }
    section = {"scene": {}, "env_counts": [1, 8], "peers": rows, "numba_speedup": speedup, "skipped": {}}
    return {"host": {}, "peers": section}


def test_peers_table_rows():
    md = peers_table(peers_json())
    lines = md.splitlines()
    table = [ln for ln in lines if ln.startswith("| ")]
    assert table[0].startswith(
        "| engine | s/sim-s/env, 1 env | s/sim-s/env, 8 envs | numba speed-up (1 / 8 envs)"
    )
    assert len(table) == 4  # header + numba, mujoco, newton-xpbd
    numba, mujoco, xpbd = table[1:]
    assert numba.startswith(
        f"| {LABELS['numba']} | 0.05 | 0.04 | 1 (reference) | +2.0 % | yes (1.00) | 97.0 % |"
    )
    # 0.5 / 0.05 and 0.2 / 0.04; mujoco stretched more than numba: an equal-or-lower-stretch ratio
    assert (
        f"| {LABELS['mujoco']}, mujoco 4.0.0 | 0.5 | 0.2 | 10× / 5× | +3.0 % | no (0.90) | 91.0 % |" == mujoco
    )
    # newton-xpbd stretched less than numba: its ratio is marked
    assert "| 20×† / 20×† |" in xpbd and "+1.0 %" in xpbd
    assert any(ln.startswith("- ") and "Genesis" in ln and "not installed" in ln for ln in lines)
    assert any(ln.startswith("†") and "+2.0 %" in ln for ln in lines)


def test_peers_table_takes_the_section_alone():
    res = peers_json()
    assert peers_table(res["peers"]) == peers_table(res)


def roofline_json() -> dict:
    part = {
        "calls": 10,
        "flops": 2.0e6,
        "divs": 1,
        "sqrts": 1,
        "bytes": 4.0e5,
        "working_set": 1,
        "s": 1.0e-4,
        "level": "l2",
        "gflops": 20.0,
        "gb_per_s": 4.0,
        "shares": {"divider": 0.8, "l2_bandwidth": 0.05, "flops_spec_peak": 0.25},
        "bound": "divider",
    }
    contact = {
        **part,
        "l2_bytes_upper": 9.0e5,
        "bound": "latency",
        "shares": {"divider": 0.1, "l2_bandwidth_upper": 0.6},
    }
    return {
        "host": {"cpu": "AMD EPYC", "llvm_cpu": "znver3", "vector_isa": "avx2", "cores": 2},
        "ceilings": {
            "ghz_add_chain": 3.2,
            "spec_flops_per_cycle": 32,
            "spec_gflops_per_core": 102.4,
            "addmul_gflops_per_core": 40.0,
            "div_g_per_s_per_core": 2.5,
            "sqrt_g_per_s_per_core": 1.5,
            "l1_triad_gb_per_s_per_core": 150.0,
            "l2_triad_gb_per_s_per_core": 60.0,
            "dram_copy_gb_per_s": 20.0,
            "dram_triad_gb_per_s": 22.0,
        },
        "seconds": {"pairs": {"degenerate": 0, "gap": 50, "outside": 10, "pushed": 40}},
        "parts": {"sweep_first": part, "contact_pass": contact},
        "frame": {
            "frame_s": 0.01,
            "sweeps": 0.005,
            "contact": 0.002,
            "predict_ground": 0.001,
            "aero": 0.001,
            "rest": 0.001,
        },
    }


def test_roofline_table_rows():
    md = roofline_table(roofline_json())
    lines = md.splitlines()
    assert (
        lines[0].startswith("Ceilings on AMD EPYC (znver3, avx2, 2 cores)") and "clock 3.20 GHz" in lines[0]
    )
    table = [ln for ln in lines if ln.startswith("| ")]
    assert len(table) == 3
    sweep, contact = table[1:]
    assert sweep.split(" | ")[1:] == ["100.0", "2.000", "400", "L2", "20.00", "4.0", "25 %", "80 %", "5 %",
                                      "the divider (divisions and square roots) |"]  # fmt: skip
    assert (
        "900 (upper bound)" in contact
        and "| – | 10 % | ≤ 60 % |" in contact
        and contact.endswith("latency (no ceiling at half or more) |")
    )
    assert (
        "10.00 ms" in lines[-1]
        and "sweeps 5.00 ms (50 %)" in lines[-1]
        and "100, of which 50 stop" in lines[-1]
        and "40 pushed" in lines[-1]
    )


def _edges(rows: int, cols: int) -> dict[str, int]:
    """Constraints of a rows x cols grid, enumerated: structural (right, down), shear (both diagonals of
    every cell), bending (two along a row or a column)."""
    cells = [(r, c) for r in range(rows) for c in range(cols)]
    inside = set(cells)
    count = {"structural": 0, "shear": 0, "bend": 0}
    for r, c in cells:
        count["structural"] += ((r, c + 1) in inside) + ((r + 1, c) in inside)
        count["shear"] += 2 * ((r + 1, c + 1) in inside)
        count["bend"] += ((r, c + 2) in inside) + ((r + 2, c) in inside)
    return count


def test_roofline_counts_every_constraint_once():
    t = {
        "grid": {"rows": 7, "cols": 5},
        "sim": {"stretch_passes": 1, "bend_once": 1, "mu_self": 0.0, "air": True},
        "pairs": {"degenerate": 0, "gap": 3, "outside": 2, "pushed": 1},
    }
    e = _edges(7, 5)
    n = roofline.part_counts(t)
    assert n["sweep_first"]["calls"] == e["structural"] + e["shear"] + e["bend"]
    assert n["sweep_later"]["calls"] == e["structural"] + e["shear"]
    assert n["aero"]["calls"] == 2 * 6 * 4  # two triangles a cell
    lanes = roofline.LANES
    assert n["sweep_first"]["flops"] == n["sweep_first"]["calls"] * lanes * roofline.COSTS["projection"].flops
    cost = roofline.COSTS
    assert (
        n["contact_pass"]["flops"]
        == 3 * cost["pair_gap"].flops + 2 * cost["pair_outside"].flops + cost["pair_push"].flops
    )
    t["sim"] = {"stretch_passes": 2, "bend_once": 0, "mu_self": 0.5, "air": False}
    n = roofline.part_counts(t)
    assert n["sweep_later"]["calls"] == 2 * e["structural"] + e["shear"] + e["bend"]
    assert "aero" not in n  # no air: no air part
    assert n["contact_pass"]["flops"] == 3 * cost["pair_gap"].flops + 2 * cost["pair_outside"].flops + (
        cost["pair_push"].flops + cost["friction"].flops
    )


def test_roofline_bound_is_the_nearest_ceiling_and_never_an_upper_bound():
    ceil = {
        "cache_bytes": {"1": 32 << 10, "2": 512 << 10},
        "l1_triad_gb_per_s_per_core": 200.0,
        "l2_triad_gb_per_s_per_core": 100.0,
        "dram_triad_gb_per_s": 20.0,
        "div_g_per_s_per_core": 8.0,
        "sqrt_g_per_s_per_core": 4.0,
        "spec_gflops_per_core": 80.0,
    }
    # 1 ms: 4e9 divisions/s (half the divider), 60 GB/s from L2 (60 %), 8 GFLOP/s (10 %)
    sweep = {"flops": 8e6, "divs": 4e6, "sqrts": 0, "bytes": 6e7, "working_set": 100 << 10}
    out = roofline.shares("sweep_first", sweep, 1e-3, ceil)
    assert out["level"] == "l2" and out["bound"] == "l2_bandwidth"
    assert abs(out["shares"]["divider"] - 0.5) < 1e-12 and abs(out["shares"]["flops_spec_peak"] - 0.1) < 1e-12
    # scalar: an eighth of each compute ceiling; its bandwidth share is an upper bound, never the bound
    pas = {"flops": 4e6, "divs": 1e5, "sqrts": 0, "bytes": 1e6, "lines": 0, "l2_bytes_upper": 9e7}
    out = roofline.shares("contact_pass", {**pas, "working_set": 300 << 10}, 1e-3, ceil)
    assert set(out["shares"]) == {"divider", "l2_bandwidth_upper", "flops_spec_peak"}
    assert abs(out["shares"]["flops_spec_peak"] - 0.4) < 1e-12 and abs(out["shares"]["divider"] - 0.1) < 1e-12
    assert out["bound"] == "latency"  # 90 % of L2 bandwidth at most, but no known share reaches half


def test_the_docs_show_the_committed_measurements():
    """docs/benchmarks.md's peers and roofline tables are the generators' output of the committed JSON."""
    import json

    root = Path(__file__).resolve().parents[2]
    doc = (root / "docs" / "benchmarks.md").read_text()
    peers = json.loads((root / "docs" / "data" / "bench_peers.json").read_text())
    roof = json.loads((root / "docs" / "data" / "roofline.json").read_text())
    assert peers_table(peers).strip() in doc
    assert roofline_table(roof).strip() in doc

"""The Markdown of docs/benchmarks.md's "Peers" and "How far from the machine's limit", made from their JSON.

``peers_table`` reads ``clothfling bench --sections peers --json PATH`` (the whole file or its
``peers`` section), ``roofline_table`` reads ``scripts/roofline.py --json PATH``; both return the
Markdown that goes into the docs as is (``python scripts/peers_table.py``), so no figure is typed by hand.
"""

from __future__ import annotations

LABELS = {
    "numba": "ours: xpbd, numba path (16 × 4)",
    "warp": "ours: xpbd, Warp CPU kernels (16 × 4)",
    "vbd": "Newton SolverVBD (our reference backend, 8 × 5)",
    "mujoco": "MuJoCo flex (flexcomp, edge equality)",
    "genesis": "Genesis PBD cloth (CPU backend)",
    "newton-style3d": "Newton SolverStyle3D",
    "newton-xpbd": "Newton SolverXPBD",
}
"""Table label of each row of ``bench.peers.ROWS``."""
NOT_EQUAL_STRETCH = "†"
"""Marks a speed-up where our numba row stretched more than the peer: not at equal or lower stretch."""


def section(res: dict) -> dict:
    """The ``peers`` section of a bench JSON, or ``res`` itself if it is one."""
    return res if "env_counts" in res else res["peers"]


def _engine(row: str, r: dict) -> str:
    label = LABELS.get(row, row)
    engine = r.get("settings", {}).get("engine")
    return f"{label}, {engine}" if engine else label


def _pct(stretch: float) -> str:
    """Peak stretch ratio as its excess over rest length."""
    return f"{100 * (stretch - 1):+.1f} %"


def _speedups(row: str, speedup: dict, counts: list[str], worse: bool) -> str:
    """numba's speed-up over ``row`` at each env count (row time / numba time)."""
    if row == "numba":
        return "1 (reference)"
    if row not in speedup:
        return "–"
    return " / ".join(f"{speedup[row][e]:.3g}×{NOT_EQUAL_STRETCH if worse else ''}" for e in counts)


def peers_table(res: dict) -> str:
    """Markdown table: per row, s per simulated s per env at each env count, numba's speed-up over it
    (row time / numba time) at each count, peak stretch, landed flat (flat fraction), coverage; then
    the skipped rows with their reasons and the footnote on unequal stretch."""
    sec = section(res)
    counts = [str(e) for e in sec["env_counts"]]
    rows, speedup = sec["peers"], sec.get("numba_speedup", {})
    base = rows.get("numba", {})
    base_stretch = base.get("max_stretch") if "skipped" not in base else None
    per = " / ".join(counts)
    head = [
        "engine",
        *(f"s/sim-s/env, {e} env{'s' if e != '1' else ''}" for e in counts),
        f"numba speed-up ({per} envs)",
        "max stretch",
        "landed flat (flat fraction)",
        "coverage",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    skipped, marked = [], False
    for row, r in rows.items():
        if "skipped" in r:
            skipped.append(f"- {LABELS.get(row, row)}: skipped, {r['skipped']}")
            continue
        worse = base_stretch is not None and base_stretch > r["max_stretch"]
        marked |= worse and row in speedup
        flat = f"{'yes' if r['landed_flat'] else 'no'} ({r['flat_fraction']:.2f})"
        cells = [
            _engine(row, r),
            *(f"{r['s_per_sim_s_per_env'][e]:.3g}" for e in counts),
            _speedups(row, speedup, counts, worse),
            _pct(r["max_stretch"]),
            flat,
            f"{100 * r['coverage']:.1f} %",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    if skipped:
        lines += ["", *skipped]
    if marked:
        lines += [
            "",
            f"{NOT_EQUAL_STRETCH} Our numba row's peak stretch ({_pct(base_stretch)}) is above this row's: "
            "the speed-up is not at equal or lower stretch.",
        ]
    return "\n".join(lines)


BOUNDS = {
    "divider": "the divider (divisions and square roots)",
    "flops_spec_peak": "the add/multiply pipes",
    "l1_bandwidth": "L1 bandwidth",
    "l2_bandwidth": "L2 bandwidth",
    "dram_bandwidth": "memory bandwidth",
    "latency": "latency (no ceiling at half or more)",
}
"""Words for ``scripts/roofline.py``'s ``bound`` of a part."""
PARTS = {
    "sweep_first": "constraint sweep, a substep's first (bending, shear, structural)",
    "sweep_later": "constraint sweep, a later one (shear, structural)",
    "contact_pass": "self-contact pass (scalar, one env after another)",
    "predict": "prediction",
    "ground": "ground contact and velocity",
    "aero": "air force",
}
"""Table label of each part of ``scripts/roofline.py``'s ``parts``."""


def _share(shares: dict, key: str) -> str:
    """A share in percent; an upper bound (``*_upper``) as "≤"."""
    k = next((k for k in shares if k.endswith(key) or k.endswith(f"{key}_upper")), None)
    if k is None:
        return "–"
    return f"{'≤ ' if k.endswith('_upper') else ''}{100 * shares[k]:.0f} %"


def roofline_table(res: dict) -> str:
    """Markdown: the ceilings line, a table of the parts (time per call, hand-counted work, attained
    rates, shares of each ceiling, the bound) and the frame's split."""
    c, host = res["ceilings"], res["host"]
    spec = (
        f"spec {c['spec_gflops_per_core']:.1f} GFLOP/s ({c['spec_flops_per_cycle']} float ops a cycle)"
        if c.get("spec_gflops_per_core")
        else "no spec peak for this CPU"
    )
    ceil = (
        f"Ceilings on {host['cpu']} ({host['llvm_cpu']}, {host['vector_isa']}, {host['cores']} cores), "
        f"one core unless noted: clock {c['ghz_add_chain']:.2f} GHz (add chain); {spec}; measured "
        f"add+multiply {c['addmul_gflops_per_core']:.1f} GFLOP/s, "
        f"division {c['div_g_per_s_per_core']:.2f} G/s, "
        f"square root {c['sqrt_g_per_s_per_core']:.2f} G/s; triad bandwidth L1 "
        f"{c['l1_triad_gb_per_s_per_core']:.0f} GB/s, L2 {c['l2_triad_gb_per_s_per_core']:.0f} GB/s; memory "
        f"(all cores) copy {c['dram_copy_gb_per_s']:.1f} GB/s, triad {c['dram_triad_gb_per_s']:.1f} GB/s."
    )
    head = [
        "part (one call, 16 envs)",
        "µs",
        "MFLOP",
        "KB moved",
        "data in",
        "GFLOP/s",
        "GB/s",
        "of flop peak",
        "of divider",
        "of bandwidth",
        "bound",
    ]
    lines = [ceil, "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    if res.get("quick"):
        lines.insert(0, "**`--quick` run: a check of the script, not figures for the docs.**\n")
    for name, p in res["parts"].items():
        moved = p.get("l2_bytes_upper", p["bytes"]) if p["level"] != "l1" else p["bytes"]
        s = p["shares"]
        cells = [
            PARTS.get(name, name),
            f"{1e6 * p['s']:.1f}",
            f"{p['flops'] / 1e6:.3f}",
            f"{moved / 1e3:.0f}{' (upper bound)' if 'l2_bytes_upper' in p else ''}",
            p["level"].upper(),
            f"{p['gflops']:.2f}",
            f"{p['gb_per_s']:.1f}",
            _share(s, "flops_spec_peak"),
            _share(s, "divider"),
            _share(s, "_bandwidth"),
            BOUNDS.get(p["bound"], p["bound"]),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    f = res["frame"]
    split = ", ".join(
        f"{k.replace('_', ' ')} {1e3 * f[k]:.2f} ms ({100 * f[k] / f['frame_s']:.0f} %)"
        for k in ("sweeps", "contact", "predict_ground", "aero", "rest")
    )
    pairs = res["seconds"]["pairs"]
    lines += [
        "",
        f"One frame of the 16-env block: {1e3 * f['frame_s']:.2f} ms; {split}. Contact pairs of the block "
        f"per pass (mean over the frame's passes): {sum(pairs.values()):.0f}, of which {pairs['gap']:.0f} "
        f"stop at the plane gap, {pairs['outside']:.0f} outside the triangle, {pairs['pushed']:.0f} pushed "
        "(with friction).",
    ]
    return "\n".join(lines)


__all__ = ["LABELS", "peers_table", "roofline_table", "section"]

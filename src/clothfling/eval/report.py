"""Markdown for the paper's Tables I and II, from eval JSON, beside the paper's own numbers."""

from __future__ import annotations

from clothfling.task.rewards import TERMS

# The paper's Tables I and II (mean, std over 500 unseen cloths), quoted for comparison only.
PAPER_TABLE_I = {
    "static-start": {
        "area": (0.68, 0.04),
        "height": (7.49, 0.11),
        "corner_x": (6.50, 0.71),
        "direction": (7.95, 1.12),
    },
    "single-length": {
        "area": (0.58, 0.1),
        "height": (6.34, 1.39),
        "corner_x": (6.82, 1.45),
        "direction": (3.75, 3.53),
    },
    "full": {
        "area": (0.69, 0.04),
        "height": (7.69, 0.14),
        "corner_x": (8.2, 0.59),
        "direction": (8.05, 1.13),
    },
}
PAPER_TABLE_II = {  # coverage [%] mean, std; % of envs above 80 %
    "static-start": (92.89, 3.17, 99.41),
    "single-length": (65.5, 19.7, 27.54),
    "full": (94.77, 2.18, 99.61),
}
LENGTH_BINS = 5


def _pm(stats: dict, scale: float = 1.0, digits: int = 3) -> str:
    return f"{stats['mean'] * scale:.{digits}f} ± {stats['std'] * scale:.{digits}f}"


def _se(res: dict, key: str, scale: float = 1.0, digits: int = 3) -> str:
    """`` [s.e.]`` over seeds of ``key`` (a ``seeds.seed_means`` key) for a pooled entry; '' for one eval."""
    if "over_seeds" not in res:
        return ""
    se = res["over_seeds"][key]["se"]
    return " [n/a]" if se is None else f" [{se * scale:.{digits}f}]"


def table_i(results: dict[str, dict]) -> str:
    """Table I: raw and weighted reward terms and r_T per method, and the paper's row.

    ``results`` are eval JSONs or pooled results.json entries (``seeds.pool``); the latter add the
    s.e. over seeds in brackets.
    """
    head = (
        "| Method | "
        + " | ".join(f"r_{k} raw | r_{k} weighted" for k in TERMS)
        + " | r_T | paper (as printed) |"
    )
    lines = [head, "|" + "---|" * (2 * len(TERMS) + 3)]
    for method, res in results.items():
        rw = res["rewards"]
        cells = [
            f"{_pm(rw[k][kind])}{_se(res, f'{k}_{kind}')}" for k in TERMS for kind in ("raw", "weighted")
        ]
        cells.append(f"{_pm(rw['total']['raw'])}{_se(res, 'total')}")
        paper = PAPER_TABLE_I.get(method)
        ref = ", ".join(f"{k} {m:g}±{s:g}" for k, (m, s) in paper.items()) if paper else "–"
        lines.append(f"| {method} | " + " | ".join(cells) + f" | {ref} |")
    return "\n".join(lines)


def table_ii(results: dict[str, dict]) -> str:
    """Table II: height-aware and projected coverage, share above 80 %, and the paper's row.

    As ``table_i``, pooled entries add the s.e. over seeds in brackets.
    """
    lines = [
        "| Method | coverage height-aware [%] | > 80 % [%] | coverage projected [%] | > 80 % [%] "
        "| flipped [%] | overlap | paper coverage [%] | paper > 80 % [%] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for method, res in results.items():
        cov = [
            f"{_pm(res['coverage'][v], 100, 2)}{_se(res, f'coverage_{v}', 100, 2)} | "
            f"{res['coverage'][v]['frac_above_80'] * 100:.2f}{_se(res, f'above_80_{v}', 100, 2)}"
            for v in ("height_aware", "projected")
        ]
        d = res["diagnostics"]
        paper = PAPER_TABLE_II.get(method)
        ref = f"{paper[0]:g} ± {paper[1]:g} | {paper[2]:g}" if paper else "– | –"
        lines.append(
            f"| {method} | {' | '.join(cov)} | {_pm(d['flipped'], 100, 1)} | {_pm(d['overlap'], 1, 2)} "
            f"| {ref} |"
        )
    return "\n".join(lines)


def coverage_by_length(result: dict, bins: int = LENGTH_BINS) -> list[dict]:
    """Mean height-aware and projected coverage in equal-width length bins."""
    rows = result["per_cloth"]
    lo = min(r["length"] for r in rows)
    hi = max(r["length"] for r in rows)
    width = (hi - lo) / bins or 1.0
    out = []
    for b in range(bins):
        a, z = lo + b * width, lo + (b + 1) * width
        sel = [r for r in rows if a <= r["length"] < z or (b == bins - 1 and r["length"] == z)]
        if sel:
            out.append(
                {
                    "length_lo": a,
                    "length_hi": z,
                    "n": len(sel),
                    "height_aware": sum(r["coverage_height_aware"] for r in sel) / len(sel),
                    "projected": sum(r["coverage_projected"] for r in sel) / len(sel),
                }
            )
    return out


def length_table(result: dict) -> str:
    lines = ["| length [m] | n | coverage height-aware [%] | coverage projected [%] |", "|---|---|---|---|"]
    for r in coverage_by_length(result):
        lines.append(
            f"| {r['length_lo']:.3f}–{r['length_hi']:.3f} | {r['n']} | {r['height_aware'] * 100:.2f} "
            f"| {r['projected'] * 100:.2f} |"
        )
    return "\n".join(lines)


def motion_summary(result: dict) -> str:
    """One paragraph on dynamics, the arms' limits and stretch (issue 15 items 3-5); '' for older JSON."""
    d = result["diagnostics"]
    if "peak_tcp_speed" not in d:
        return ""
    v, lim, area = d["peak_tcp_speed"], d["limits"], d["mesh_area_ratio"]
    return (
        f"Dynamics: peak TCP speed {_pm(v, 1, 2)} m/s (>= 1 m/s on {v['frac_above_1'] * 100:.1f} % of "
        f"cloths); fling flag on {d['fling_frac'] * 100:.1f} %. "
        f"Limits ({result.get('limits')}): {lim['within_frac'] * 100:.1f} % of cloths ran within the "
        f"Panda's joint position, velocity and acceleration limits; {lim['time_scaled_frac'] * 100:.1f} % "
        f"were time-scaled (x{lim['time_scale']['mean']:.2f} mean, x{lim['time_scale']['max']:.2f} max); "
        f"worst ratios as run: velocity {lim['qd_ratio']['max']:.2f}, "
        f"acceleration {lim['qdd_ratio']['max']:.2f}, "
        f"jerk {lim['jerk_ratio']['max']:.2f}, TCP speed {lim['cart_speed_ratio']['max']:.2f}; as "
        f"commanded: velocity {lim['requested_qd_ratio']['max']:.2f}, acceleration "
        f"{lim['requested_qdd_ratio']['max']:.2f}. "
        f"Coverage max {d['coverage_max']['height_aware'] * 100:.2f} % (projected "
        f"{d['coverage_max']['projected'] * 100:.2f} %) against a mesh-area ratio of at most "
        f"{area['max']:.4f}."
    )


def physics_text(physics: dict[str, str]) -> str:
    """``evaluate.physics_of``'s dict as Markdown: air `off`, limits `time-scale`, robot `panda`."""
    return ", ".join(f"{k} `{v}`" for k, v in physics.items())


def physics_line(result: dict) -> str:
    """The named physics of an eval JSON or pooled entry, as one line (older JSON: what it says)."""
    p = result.get("physics") or {"limits": result.get("limits")}
    return f"Physics: {physics_text(p)} (docs/physics.md)."


def eval_markdown(result: dict) -> str:
    """One method's evaluation as Markdown."""
    method = result["method"]
    return (
        "\n\n".join(
            [
                f"# Evaluation: {method} on {result['n_cloths']} unseen cloths (seed {result['seed']})",
                f"Checkpoint: `{result['checkpoint']}`",
                physics_line(result),
                "## Table I — rewards (mean ± std)",
                table_i({method: result}),
                "## Table II — coverage",
                table_ii({method: result}),
                "## Coverage vs cloth length",
                length_table(result),
                f"Safety violations: {result['diagnostics']['safety_violation_frac'] * 100:.1f} % of cloths; "
                f"diverged: {result['diagnostics']['diverged']}.",
                *filter(None, [motion_summary(result)]),
            ]
        )
        + "\n"
    )

"""Markdown for several seeds per method: the caption, a per-seed table, and the method comparisons.

The comparisons answer the paper's claim directly (full beats static-start and single-length on r_T),
so each gets a plain-words verdict: the sign of our gap against the paper's, and whether the gap is
larger than two standard errors. The s.e. over seeds is the one that counts when there are >= 2 seeds
(another training run moves the mean by about that much); with one seed only the per-cloth paired
s.e. exists, and it says nothing about seed-to-seed variation, which the verdict then says.
"""

from __future__ import annotations

from clothfling.eval.report import PAPER_TABLE_I, PAPER_TABLE_II

PAPER_COMPARED = {
    "r_T": {m: sum(v[0] for v in terms.values()) for m, terms in PAPER_TABLE_I.items()},
    "coverage": {m: v[0] for m, v in PAPER_TABLE_II.items()},
    "corner_x": {m: terms["corner_x"][0] for m, terms in PAPER_TABLE_I.items()},
}
"""The paper's means per metric: r_T as the sum of its printed Table I terms, coverage [%] from Table
II, corner-x as printed in Table I (weighted by our reading); only their signs are compared."""
SHOWN = {"r_T": (1.0, 2, ""), "coverage": (100.0, 2, " pp"), "corner_x": (1.0, 3, " m")}
"""metric -> (scale, decimals, unit) of our differences as printed (coverage in percentage points)."""
RESOLVED_SE = 2.0
"""A gap counts as measured, not noise, when it exceeds this many standard errors."""


def _num(value: float | None, scale: float = 1.0, digits: int = 3) -> str:
    return "n/a" if value is None else f"{value * scale:.{digits}f}"


def seeds_caption(results: dict[str, dict]) -> str:
    """What the ± and the [s.e.] in Tables I and II mean, with each method's seeds."""
    seeds = "; ".join(f"{m}: {', '.join(map(str, r['train_seeds']))}" for m, r in results.items())
    return (
        f"Ours: mean ± std over cloths, pooled over the training seeds ({seeds}; the same unseen cloths "
        "for every seed and method), and in brackets the s.e. of the mean over seeds (sample std of the "
        "per-seed means / √n_seeds; n/a with one seed). The paper's: mean ± std over its 500 cloths."
    )


def per_seed_table(results: dict[str, dict]) -> str:
    """One row per method and training seed: the means that the s.e. over seeds is computed from."""
    lines = [
        "| method | seed | r_T | coverage height-aware [%] | > 80 % [%] | r_corner-x raw [m] | fling [%] "
        "| within limits [%] | checkpoint |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for method, res in results.items():
        for seed, s in res["per_seed"].items():
            cov, d = s["coverage"]["height_aware"], s["diagnostics"]
            fling = _num(d.get("fling_frac"), 100, 1)
            within = _num(d["limits"]["within_frac"], 100, 1) if "limits" in d else "n/a"
            lines.append(
                f"| {method} | {seed} | {s['rewards']['total']['raw']['mean']:.3f} | {cov['mean'] * 100:.2f} "
                f"| {cov['frac_above_80'] * 100:.2f} | {s['rewards']['corner_x']['raw']['mean']:.3f} "
                f"| {fling} | {within} | `{s['checkpoint']}` |"
            )
    return "\n".join(lines)


def _pm_se(stats: dict, metric: str) -> str:
    scale, digits, unit = SHOWN[metric]
    if stats["se"] is None:
        return f"{stats['mean'] * scale:+.{digits}f}{unit} (s.e. n/a)"
    return f"{stats['mean'] * scale:+.{digits}f} ± {stats['se'] * scale:.{digits}f}{unit}"


def _judged(diff: dict) -> dict:
    """The spread a verdict rests on: over seeds with >= 2, else the per-cloth one."""
    return diff["over_seeds"] if diff["over_seeds"]["se"] is not None else diff["per_cloth"]


def verdict(diff: dict, paper_gap: float) -> str:
    """Whether our gap has the paper's sign, and in how many s.e. ('not resolved' within RESOLVED_SE)."""
    stats = _judged(diff)
    agrees = (stats["mean"] > 0) == (paper_gap > 0) and stats["mean"] != 0
    word = "agrees" if agrees else "disagrees"
    if stats["se"] is None or stats["se"] == 0:
        return f"{word} (no s.e.)"
    ratio = abs(stats["mean"]) / stats["se"]
    if ratio > RESOLVED_SE:
        return f"{word} ({ratio:.1f} s.e.)"
    return f"{word} in sign, not resolved ({ratio:.1f} s.e. < {RESOLVED_SE:g})"


def comparison_table(comparisons: dict[str, dict], base: str = "full") -> str:
    """``base`` minus each method: ours over seeds and per cloth (seed 0), the paper's, agreement."""
    lines = [
        f"| {base} − method | metric | ours, over seeds (± s.e., n) | ours, per cloth on seed s "
        "(± paired s.e.) | paper | ordering |",
        "|---|---|---|---|---|---|",
    ]
    for other, by_metric in comparisons.items():
        for metric, diff in by_metric.items():
            paper = PAPER_COMPARED[metric]
            gap = paper[base] - paper[other] if base in paper and other in paper else None
            pc = diff["per_cloth"]
            lines.append(
                f"| {other} | {metric} | {_pm_se(diff['over_seeds'], metric)}, n = {diff['over_seeds']['n']} "
                f"| {_pm_se(pc, metric)}, s = {pc['seed']} | {'–' if gap is None else f'{gap:+.2f}'} "
                f"| {'–' if gap is None else verdict(diff, gap)} |"
            )
    return "\n".join(lines)


def ordering_lines(comparisons: dict[str, dict], base: str = "full") -> list[str]:
    """One sentence per compared method on mean r_T: our gap, its s.e., and the paper's ordering."""
    paper = PAPER_COMPARED["r_T"]
    out = []
    for other, by_metric in comparisons.items():
        if other not in paper or base not in paper:
            continue
        diff, gap = by_metric["r_T"], paper[base] - paper[other]
        stats, over = _judged(diff), diff["over_seeds"]
        basis = (
            f"s.e. over {over['n']} seeds"
            if over["se"] is not None
            else f"per-cloth paired s.e. on seed {diff['per_cloth']['seed']}; one seed, so seed-to-seed "
            "variation is not in it"
        )
        side = "above" if gap > 0 else "below"
        out.append(
            f"**{base} vs {other}** on mean r_T: ours {base} − {other} = {stats['mean']:+.3f} ± "
            f"{_num(stats['se'])} ({basis}). The paper has {base} {side} {other} ({paper[base]:.2f} vs "
            f"{paper[other]:.2f}, its Table I terms summed): ours {verdict(diff, gap)}."
        )
    return out

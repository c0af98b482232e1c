"""The fling frontier grid (``scripts/frontier_grid.py``) as a Markdown table and one plot.

    python scripts/frontier_table.py [--grid docs/data/frontier_grid] [--plot docs/data/frontier_grid.png]

For each combination (air, limits, search, seed) and suite length: the farthest corner-x of a flat
fling, in the search (any episode with the fling flag and >= 95 % coverage) and re-scored (a winner
whose re-runs on 4 fresh cloths within 1 cm all set the flag, with mean coverage >= 95 %; its mean
corner-x). "-" where none. A summary line per physics takes the best over searches and seeds.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from frontier_grid import AIRS, LIMITS, METHODS, SEEDS, combos, name

FLAT = 0.95
"""Coverage at or above which a landing counts as flat (the issue's criterion)."""


def farthest(per: dict) -> tuple[float | None, float | None]:
    """(search, re-scored) farthest corner-x [m] of a flat fling on one length."""
    search = [cx for cx, cov, fl in per["points"] if fl and cov >= FLAT]
    fresh = [w["rescored"] for w in per["winners"]]
    kept = [r[1] for r in fresh if r[2] >= 1.0 and r[3] >= 1.0 and r[0] >= FLAT]
    return max(search, default=None), max(kept, default=None)


def load(grid: Path) -> dict:
    """{combination: [(search, rescored) per length]} for every finished combination."""
    out = {}
    for combo in combos():
        path = grid / f"{name(*combo)}.json"
        if path.exists():
            lengths = json.loads(path.read_text())["frontier"]["lengths"]
            out[combo] = [farthest(per) for per in lengths]
    return out


def _cell(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def table(results: dict, lengths: list[float]) -> str:
    """The Markdown table: one row per combination, then the best per physics."""
    head = " | ".join(f"L = {L:.3f} m" for L in lengths)
    lines = [f"| air | limits | search | seed | {head} |", "|---|---|---|---|" + "---|" * len(lengths)]
    for combo, cells in results.items():
        air, limits, method, seed = combo
        row = " | ".join(f"{_cell(r)} ({_cell(s)})" for s, r in cells)
        lines.append(f"| {air} | {limits} | {method} | {seed} | {row} |")
    lines += [
        "",
        "| air | limits | best re-scored flat fling per length [m] | reaches 0.80 m on every length |",
    ]
    lines.append("|---|---|---|---|")
    for air in AIRS:
        for limits in LIMITS:
            runs = [cells for (a, lim, _, _), cells in results.items() if (a, lim) == (air, limits)]
            if not runs:
                continue
            best = [
                max((c[k][1] for c in runs if c[k][1] is not None), default=None) for k in range(len(lengths))
            ]
            every = all(b is not None and b >= 0.80 for b in best)
            lines.append(
                f"| {air} | {limits} | {' / '.join(map(_cell, best))} ({len(runs)} runs) | {every} |"
            )
    return "\n".join(lines)


def plot(results: dict, lengths: list[float], path: Path) -> None:
    """Re-scored farthest flat fling per length, one panel per air model, a colour per limits."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(AIRS), figsize=(11, 4), sharey=True)
    markers = {
        (m, s): mk for (m, s), mk in zip([(m, s) for m in METHODS for s in SEEDS], "os^v", strict=True)
    }
    for ax, air in zip(axes, AIRS, strict=True):
        for j, limits in enumerate(LIMITS):
            for (a, lim, method, seed), cells in results.items():
                if (a, lim) != (air, limits):
                    continue
                xs = [L + 0.008 * (j - 1) for L, (_, r) in zip(lengths, cells, strict=True) if r is not None]
                ys = [r for _, r in cells if r is not None]
                ax.scatter(
                    xs,
                    ys,
                    marker=markers[(method, seed)],
                    color=f"C{j}",
                    s=36,
                    label=f"{limits}" if (method, seed) == (METHODS[0], SEEDS[0]) else None,
                )
        ax.axhline(0.80, color="k", lw=0.8, ls="--")
        ax.set_title(f"air {air}")
        ax.set_xlabel("cloth length [m]")
        ax.set_xticks(lengths)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("farthest flat fling, re-scored: corner-x [m]")
    axes[0].legend(title="limits (o s ^ v: cem s0 s1, cmaes s0 s1)", fontsize=8)
    fig.suptitle("Fling frontier: flag set on 4 fresh cloths, coverage >= 95 %; dashed: 0.80 m")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid", type=Path, default=Path("docs/data/frontier_grid"))
    parser.add_argument("--plot", type=Path, default=Path("docs/data/frontier_grid.png"))
    args = parser.parse_args()
    results = load(args.grid)
    first = next(iter(results))
    lengths = [
        p["length"]
        for p in json.loads((args.grid / f"{name(*first)}.json").read_text())["frontier"]["lengths"]
    ]
    print(table(results, lengths))
    plot(results, lengths, args.plot)
    print(f"\nplot: {args.plot}")


if __name__ == "__main__":
    main()

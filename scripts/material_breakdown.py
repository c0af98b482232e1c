"""Print the per-material breakdown (``clothfling report``'s "By material" section) from stored evals.

For run folders that keep their eval.json but not their weights, or whose eval predates the current
eval version, so that ``clothfling report`` would evaluate them again (docs/materials.md):

    python scripts/material_breakdown.py policies/variety-next/*
"""

from __future__ import annotations

import argparse
from pathlib import Path

from clothfling.eval.breakdown import material_section
from clothfling.eval.reproduce import group_runs
from clothfling.eval.results import read_results


def pooled_rows(run_dirs: list[Path]) -> dict[str, list[dict]]:
    """Per method (from each folder's config), the per-cloth rows of every seed's eval.json."""
    runs = group_runs(run_dirs)
    return {
        method: [row for d in by_seed.values() for row in read_results(d / "eval.json")["per_cloth"]]
        for method, by_seed in runs.items()
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=Path, help="run folders with config.json and eval.json")
    args = parser.parse_args()
    section = material_section(pooled_rows(args.folders))
    if not section:
        raise SystemExit("material_breakdown: the evals' cloths share one material; nothing to break down")
    print("\n\n".join(section))


if __name__ == "__main__":
    main()

"""Summarise ``clothfling export`` reports (report.json) into one small JSON: per run, the cloths within
each Panda limit and the worst ratios, so the docs can quote the 1 kHz check without its 2.6 MB report.

    python scripts/export_summary.py --out docs/data/export_1khz.json runs/export/full runs/export/full-s1
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

from clothfling.atomic import atomic_write_text
from clothfling.export.run import passed_by_limit
from clothfling.robot.limits import LIMIT_KINDS


def summary(report: dict, model: str = "panda") -> dict:
    """One report's counts and worst-ratio quantiles for ``model``'s table."""
    cloths = report["cloths"]
    ratios = {k: sorted(c["limits"][model][k]["ratio"] for c in cloths) for k in LIMIT_KINDS}
    return {
        "source": report["source"],
        "seed": report["seed"],
        "n_cloths": report["n_cloths"],
        "placement_only": report["placement_only"],
        "passed_all": report["passed"][model],
        "passed_by_limit": passed_by_limit(cloths, model),
        "ratio_median": {k: statistics.median(v) for k, v in ratios.items()},
        "ratio_max": {k: v[-1] for k, v in ratios.items()},
        "q_broken": [i for i, c in enumerate(cloths) if not c["limits"][model]["q"]["ok"]],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=Path, help="export --out folders with a report.json")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    out = {f.name: summary(json.loads((f / "report.json").read_text())) for f in args.folders}
    atomic_write_text(args.out, json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()

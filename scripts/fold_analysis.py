"""Where a policy's folds are: flat and folded landings of short cloths, and flips between near lengths.

    python scripts/fold_analysis.py policies/with-air/full policies/with-air/full-s1 policies/with-air/full-s2

Reads each run folder's ``eval.json`` (per-cloth results). Short cloths are those below 0.60 m. A flip
is a pair of eval cloths whose lengths differ by less than 1 mm, one landing flat (coverage >= 95 %)
and the other folded (< 80 %); the eval cloths share one material, so only the length differs. Many
flips mean the landing is bistable there: a change of length far below anything the policy can act
on decides between flat and folded. Also the mean reward terms of folded and flat short cloths, to
show whether the reward prefers the fold, and the fraction above 80 % per 5 cm band of length.
"""

import json
import sys
from pathlib import Path

import numpy as np

from clothfling.eval.results import read_results

SHORT, FLAT, FOLDED, NEAR, BAND = 0.60, 0.95, 0.80, 0.001, 0.05
TERMS = ("total", "area_weighted", "corner_x_weighted", "direction_weighted", "corner_x_raw")


def summary(per_cloth: list[dict]) -> dict:
    """Counts, flips and mean terms of one eval's per-cloth list."""
    rows = sorted(per_cloth, key=lambda c: c["length"])
    length = np.array([c["length"] for c in rows])  # (C,) [m]
    cov = np.array([c["coverage_height_aware"] for c in rows])  # (C,)
    flat, folded = cov >= FLAT, cov < FOLDED
    near = np.diff(length) < NEAR  # (C - 1,)
    flips = near & ((flat[:-1] & folded[1:]) | (folded[:-1] & flat[1:]))
    short = length < SHORT
    bands = [(round(lo, 2), round(lo + BAND, 2)) for lo in np.arange(0.45, 0.70 - 1e-9, BAND)]
    out = {
        "short": int(short.sum()),
        "short_flat": int((short & flat).sum()),
        "short_folded": int((short & folded).sum()),
        "folded_median_coverage": float(np.median(cov[short & folded])) if (short & folded).any() else None,
        "flips_within_1mm": int(flips.sum()),
        "above_80_per_band": {
            f"{lo:.2f}-{hi:.2f}": round(float((cov[(length >= lo) & (length < hi)] > FOLDED).mean()), 3)
            for lo, hi in bands
        },
    }
    for key in TERMS:
        vals = np.array([c[key] for c in rows])
        for name, mask in (("folded", short & folded), ("flat", short & flat)):
            out[f"{key}_{name}"] = round(float(vals[mask].mean()), 3) if mask.any() else None
    return out


def main() -> None:
    for run in sys.argv[1:]:
        per_cloth = read_results(Path(run) / "eval.json")["per_cloth"]
        print(json.dumps({"run": run, **summary(per_cloth)}))


if __name__ == "__main__":
    main()

"""Issue 32 item 3: the fling frontier for air {off, drag-lift} x limits {time-scale, velocity, off},
with two search methods (CEM, CMA-ES) and two search seeds: 24 ``clothfling bench --sections frontier``
runs, each resumable (its state file holds every finished generation; a finished run is skipped).

    python scripts/frontier_grid.py [--out docs/data/frontier_grid] [--state runs/frontier_grid] [--only N/M]

``--only k/m`` runs every m-th combination starting at k, so two processes can share the grid. The
searches are the issue's own: fling targets 0.5 / 0.6 / 0.7 m, 8 generations x 16 per target and
length, ``fling`` preset, winners re-scored on fresh cloths. ``scripts/frontier_table.py`` reads the
JSONs into docs/benchmarks.md's table and plot.
"""

from __future__ import annotations

import argparse
import itertools
import os
import subprocess
import sys
from pathlib import Path

AIRS = ("off", "drag-lift")
LIMITS = ("time-scale", "velocity", "off")
METHODS = ("cem", "cmaes")
SEEDS = (0, 1)


def combos() -> list[tuple[str, str, str, int]]:
    """Every (air, limits, method, seed), in a fixed order (the paper's physics first)."""
    return list(itertools.product(AIRS, LIMITS, METHODS, SEEDS))


def name(air: str, limits: str, method: str, seed: int) -> str:
    """The file stem of one combination's JSON and state."""
    return f"{air}_{limits}_{method}_s{seed}"


def command(combo, out: Path, state: Path) -> list[str]:
    """The bench command line of one combination."""
    air, limits, method, seed = combo
    stem = name(*combo)
    return [
        "clothfling", "bench", "--sections", "frontier",
        "--frontier-targets", "--frontier-fling-targets", "0.5", "0.6", "0.7",
        "--frontier-air", air, "--frontier-limits", limits,
        "--frontier-search", method, "--frontier-seed", str(seed),
        "--frontier-state", str(state / f"{stem}_state.pt"), "--json", str(out / f"{stem}.json"),
    ]  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/data/frontier_grid"))
    parser.add_argument("--state", type=Path, default=Path("runs/frontier_grid"))
    parser.add_argument("--only", default="0/1", help="k/m: every m-th combination from k")
    args = parser.parse_args()
    k, m = (int(v) for v in args.only.split("/"))
    args.out.mkdir(parents=True, exist_ok=True)
    args.state.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    for combo in combos()[k::m]:
        if (args.out / f"{name(*combo)}.json").exists():
            continue
        print("frontier", name(*combo), flush=True)
        done = subprocess.run(command(combo, args.out, args.state), env=env, check=False)
        if done.returncode != 0:
            sys.exit(done.returncode)


if __name__ == "__main__":
    main()

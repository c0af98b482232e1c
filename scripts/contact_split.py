"""Share of the pair search and the pair projection in the numba cloth frame, in a FlingEnv episode.

    python scripts/contact_split.py          # quick preset, 32 envs, one random-action episode

Wraps the backend's ``step`` and, every 25th frame, re-runs block 0's pair search and its 64
projections per frame on that frame's state, timing them; the sums, scaled by 25, estimate their
share of block 0's frame time. What the re-runs write (pair lists, block 0's scratch) is rebuilt at
the next frame's start, so the episode itself is unchanged. Each re-run is one Python call per lane,
so the numba dispatch is in the timings: an upper estimate of the kernels' share.
Prints one JSON line, with the pairs per env and the busiest env of the block.
"""

import json
import time

import numpy as np
import torch

from clothfling.presets import env_preset
from clothfling.sim.xpbd.numba.contact import find_pairs
from clothfling.sim.xpbd.numba.kernels import LANES
from clothfling.sim.xpbd.numba.push import project_pairs
from clothfling.task.env import NUM_ACTIONS, FlingEnv

EVERY = 25
"""Frames between two re-timed frames."""


def time_parts(cl, stamp: int) -> tuple[float, float, np.ndarray]:
    """(search s, projection s, pairs per lane (L,)) of block 0 on the current state."""
    pairs, count = cl._views[10], cl._views[11]
    x, xp, v, w = cl._scratch[0][0], cl._scratch[2][0], cl._scratch[1][0], cl._scratch[4][0]
    rows, geo = cl._lanes[0][0], cl._lanes[1][0]
    tab = tuple(a[0] for a in cl._tables)
    reach, inv, _ = cl._search()
    p = cl._frame_params()
    live = [lan for lan in range(LANES) if rows[lan] > 0]
    consts = (p.thickness, p.dt, p.mu_self)
    lane_args = [
        (lan, lan * cl.n_max, count[lan], pairs[0][lan], pairs[1][lan], pairs[2][lan], *consts)
        for lan in live
        if count[lan] > 0
    ]
    t0 = time.perf_counter()
    for lan in live:
        args = (x, lan, lan * cl.n_max, rows[lan], p.cols, geo[0, lan], geo[1, lan], reach, inv)
        find_pairs(*args, pairs[0][lan], pairs[1][lan], pairs[2][lan], tab, stamp + 2 * lan)
    t1 = time.perf_counter()
    for _ in range(p.substeps * p.iterations):
        for args in lane_args:
            project_pairs(x, w, xp, v, *args)
    return t1 - t0, time.perf_counter() - t1, count[:LANES].copy()


def main() -> None:
    torch.set_num_threads(1)
    cfg = env_preset("quick")
    env = FlingEnv(cfg)
    cl, step = env.cloth, env.cloth.step
    acc = {"frames": 0, "frame_s": 0.0, "search_s": 0.0, "project_s": 0.0, "pairs": []}

    def timed(grasp):
        t = time.perf_counter()
        step(grasp)
        acc["frame_s"] += time.perf_counter() - t
        acc["frames"] += 1
        if acc["frames"] % EVERY == 0:
            s, pr, n = time_parts(cl, 10**9 + 64 * acc["frames"])
            acc["search_s"] += EVERY * s
            acc["project_s"] += EVERY * pr
            acc["pairs"].append(n)

    env.step(torch.zeros(cfg.num_envs, NUM_ACTIONS))  # warm-up: compiles or loads the kernels
    cl.step = timed
    env.step(0.5 * torch.randn(cfg.num_envs, NUM_ACTIONS, generator=torch.Generator().manual_seed(0)))
    pairs = np.array(acc.pop("pairs"))  # (samples, L)
    acc.update(pairs_mean=float(pairs.mean()), busiest_env_mean=float(pairs.max(1).mean()))
    print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in acc.items()}))


if __name__ == "__main__":
    main()

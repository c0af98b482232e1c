"""Microseconds per call of the CPU cloth path's per-substep kernels on block 0 of a 32-env ``quick`` env.

One zero-action ``FlingEnv.step`` fills block 0's lane-innermost scratch (16 envs of different
lengths); each kernel then runs on it in a loop, best of 9 rounds of 300 calls (a kernel's inputs
drift as it runs, its cost does not). ``constraints_0`` is a substep's first Gauss-Seidel sweep (with
the bending), ``constraints_1`` a later one. Single-threaded, so two processes on two cores can be
compared side by side. Prints one JSON line. For A/B runs across commits: ``PYTHONPATH=OTHER/src``
(see ``episodes_per_s.py``), with ``NUMBA_CACHE_DIR`` empty after a kernel edit (CONTRIBUTING.md).
"""

import json
import time

import torch

import clothfling
from clothfling.presets import env_preset
from clothfling.sim.xpbd.numba import frame as cf
from clothfling.sim.xpbd.numba.kernels import aero, constraints
from clothfling.task.env import NUM_ACTIONS, FlingEnv


def best_us(fn, rounds: int = 9, calls: int = 300) -> float:
    """The fastest round's microseconds per call of fn()."""
    best = float("inf")
    for _ in range(rounds):
        fn()
        t = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t) / calls)
    return round(best * 1e6, 2)


def main() -> None:
    torch.set_num_threads(1)
    cfg = env_preset("quick")
    env = FlingEnv(cfg)
    env.step(torch.zeros(cfg.num_envs, NUM_ACTIONS))
    cloth = env.cloth
    x, v, xp, f, w, lam = (a[0] for a in cloth._scratch)
    rows, geo, gf, gt, held, mat = (a[0] for a in cloth._lanes)
    p = cloth._frame_params()
    cols, rows_max = cloth.cols, int(rows.max())
    n_all, dt = rows_max * cols, p.dt
    kernels = {
        "predict": lambda: cf.predict(x, v, xp, f, w, n_all, dt, p.gravity, mat[2], rows, cols),
        "ground": lambda: cf.ground_and_velocity(x, v, xp, w, n_all, dt, p.thickness, mat[3], rows, cols),
        "aero": lambda: aero(x, v, f, rows_max, cols, p.k_drag, p.k_lift, rows),
        "constraints_0": lambda: constraints(x, w, lam, rows_max, cols, geo, p, 0, rows, mat),
        "constraints_1": lambda: constraints(x, w, lam, rows_max, cols, geo, p, 1, rows, mat),
    }
    out = {"src": clothfling.__file__, "rows": rows.tolist()}
    out["us"] = {name: best_us(fn) for name, fn in kernels.items()}
    print(json.dumps(out))


if __name__ == "__main__":
    main()

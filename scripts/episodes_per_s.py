"""Episodes/s of one 32-env ``quick`` FlingEnv.step, zero and random actions, in this process's code.

For A/B runs across commits, one process each on a quiet machine: ``python scripts/episodes_per_s.py``
for this checkout, ``PYTHONPATH=OTHER/src python scripts/episodes_per_s.py`` for another checkout
(``git worktree add OTHER REV``), and JSON overrides of ``env.limits``, ``sim`` or (prefixed)
``cloth`` fields, e.g. ``'{"cpu_impl": "warp"}'``, ``'{"limits": "off"}'`` or
``'{"cloth.self_contact": false}'``; ``--repeat N`` times each kind of step N times (the median
is the figure: one step's wall time on 2 cores varies by up to ~25 %). Prints one JSON line.
"""

import argparse
import dataclasses
import json
import statistics
import time

import torch

import clothfling
from clothfling.presets import env_preset
from clothfling.task.env import NUM_ACTIONS, FlingEnv


def main() -> None:
    torch.set_num_threads(1)  # as the CLI does on the CPU
    ap = argparse.ArgumentParser()
    ap.add_argument("overrides", nargs="?", default="{}")
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    cfg = env_preset("quick")
    overrides = json.loads(args.overrides)
    extra = dict(overrides)
    if "limits" in extra:
        cfg = dataclasses.replace(cfg, limits=extra.pop("limits"))
    cloth = {k.removeprefix("cloth."): extra.pop(k) for k in list(extra) if k.startswith("cloth.")}
    if cloth:
        cfg = dataclasses.replace(cfg, cloth=dataclasses.replace(cfg.cloth, **cloth))
    if extra:
        cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, **extra))
    env = FlingEnv(cfg)
    zero = torch.zeros(cfg.num_envs, NUM_ACTIONS)
    env.step(zero)  # warm-up: kernels compiled or loaded
    rand = 0.5 * torch.randn(cfg.num_envs, NUM_ACTIONS, generator=torch.Generator().manual_seed(0))
    out = {"src": clothfling.__file__, "overrides": overrides}
    for name, actions in (("zero", zero), ("random", rand)):
        walls = []
        for _ in range(args.repeat):
            t = time.perf_counter()
            env.step(actions)
            walls.append(time.perf_counter() - t)
        wall = statistics.median(walls)
        out[name] = {
            "wall_s": [round(w, 3) for w in walls],
            "episodes_per_s": round(cfg.num_envs / wall, 3),
        }
    print(json.dumps(out))


if __name__ == "__main__":
    main()

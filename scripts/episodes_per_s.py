"""Episodes/s of one 32-env ``quick`` FlingEnv.step, zero and random actions, in this process's code.

For A/B runs across commits, one process each on a quiet machine: ``python scripts/episodes_per_s.py``
for this checkout, ``PYTHONPATH=OTHER/src python scripts/episodes_per_s.py`` for another checkout
(``git worktree add OTHER REV``), and JSON overrides of ``env.limits``, ``sim`` or (prefixed)
``cloth`` fields, e.g. ``'{"cpu_impl": "warp"}'``, ``'{"limits": "off"}'`` or
``'{"cloth.self_contact": false}'``. Prints one JSON line.
"""

import dataclasses
import json
import sys
import time

import torch

import clothfling
from clothfling.presets import env_preset
from clothfling.task.env import NUM_ACTIONS, FlingEnv


def main() -> None:
    torch.set_num_threads(1)  # as the CLI does on the CPU
    cfg = env_preset("quick")
    extra = json.loads(sys.argv[1]) if len(sys.argv) > 1 else {}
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
    out = {"src": clothfling.__file__, "overrides": sys.argv[1:]}
    for name, actions in (("zero", zero), ("random", rand)):
        t = time.perf_counter()
        env.step(actions)
        wall = time.perf_counter() - t
        out[name] = {"wall_s": round(wall, 3), "episodes_per_s": round(cfg.num_envs / wall, 3)}
    print(json.dumps(out))


if __name__ == "__main__":
    main()

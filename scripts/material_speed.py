"""CPU time per env-frame of the swing scene on one thread, for comparing two source trees.

Process CPU time is far less sensitive than wall time to other jobs on a shared machine. Run it with
``PYTHONPATH`` set to each tree in turn (docs/materials.md#speed):
``PYTHONPATH=src python scripts/material_speed.py numba 32 60``.
"""

from __future__ import annotations

import json
import sys
import time

import torch

from clothfling.bench.scenes import grasp_from_mid, hang, swing_mid, swing_schedule
from clothfling.config import ClothCfg, SimCfg
from clothfling.sim import make_cloth


def main(impl: str, envs: int, frames: int) -> dict:
    """Best of 3 CPU seconds over the swing's first ``frames`` frames, per env-frame [us]."""
    sim = SimCfg(cpu_impl=impl, cpu_threads=1)
    g0 = grasp_from_mid(swing_mid(0.0, envs), 0.7)
    cloth = make_cloth(ClothCfg(), sim, torch.full((envs,), 0.7), g0)
    hang(cloth, g0, sim.frame_dt)
    schedule = list(swing_schedule(envs, 0.7, 1.0, 1.0, sim.frame_dt))[:frames]
    best = float("inf")
    for _ in range(3):
        t = time.process_time()
        for _, target, _ in schedule:
            cloth.step(target)
        best = min(best, time.process_time() - t)
    return {"impl": impl, "envs": envs, "cpu_us_per_env_frame": 1e6 * best / (envs * len(schedule))}


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]))))

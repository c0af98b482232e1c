"""One-off check: the nominal 0.45 m slow lay-down (release) on VBD 32 substeps at N iterations.

Why: xpbd ends this motion with the free edge curled into a ridge (coverage ~0.63) that VBD 32 x 5
lays flat. Run ``python docs/diagnostics/lay_ridge_vbd.py 15`` (~9 min) and ``... 5`` (~3 min).
"""

import sys
import time

import torch

from clothfling.bench_fidelity import suite_metrics
from clothfling.bench_scenes import HANG_Z, grasp_from_mid, motion_suite, run_suite
from clothfling.config import ClothCfg, SimCfg
from clothfling.sim import make_cloth

cfg = ClothCfg()
motion = next(m for m in motion_suite() if m.name == "lay_down_slow_release")
iterations = int(sys.argv[1])
lengths = torch.tensor([0.45])
sim = SimCfg(backend="vbd", vbd_substeps=32, vbd_iterations=iterations)
cloth = make_cloth(cfg, sim, lengths, grasp_from_mid(torch.tensor([[0.0, 0.0, HANG_Z]]), cfg.width))
t = time.perf_counter()
run_suite(cloth, [motion], cfg.width, 0.5, sim.frame_dt)
metrics = {k: round(float(v[0]), 3) for k, v in suite_metrics(cloth, lengths, cfg.width).items()}
print(f"VBD 32 x {iterations}: {metrics} ({time.perf_counter() - t:.0f} s)")

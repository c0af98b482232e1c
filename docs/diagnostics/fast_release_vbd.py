"""One-off check: the 0.45 m fast release over the five-member timing ensemble on VBD N x 15 and xpbd.

Why: the fast release is the fling that misses the 5-point goal at VBD 32 x 15 (-8.3 +- 4.6), and its
gap sits at 0.45 m, where VBD's members land flat or folded by timing. If VBD is still converging in
its step there, a finer VBD moves toward xpbd. Run ``python docs/diagnostics/fast_release_vbd.py 64``
(~35 min on one core).
"""

import sys
import time

import torch

from clothfling.bench_fidelity import suite_metrics
from clothfling.bench_scenes import HANG_Z, TIME_SCALES, grasp_from_mid, motion_suite, run_suite
from clothfling.config import ClothCfg, SimCfg
from clothfling.sim import make_cloth

cfg = ClothCfg()
motion = next(m for m in motion_suite() if m.name == "fling_fast_release")
runs = [motion.scaled(s) for s in TIME_SCALES]  # one env per member
lengths = torch.full((len(runs),), 0.45)
mid0 = torch.tensor([0.0, 0.0, HANG_Z]).expand(len(runs), 3)
for name, sim in (
    ("xpbd 16 x 4", SimCfg()),
    (f"VBD {sys.argv[1]} x 15", SimCfg(backend="vbd", vbd_substeps=int(sys.argv[1]), vbd_iterations=15)),
):
    cloth = make_cloth(cfg, sim, lengths, grasp_from_mid(mid0, cfg.width))
    t = time.perf_counter()
    run_suite(cloth, runs, cfg.width, 0.5, sim.frame_dt)
    cov = suite_metrics(cloth, lengths, cfg.width)["coverage"]
    members = ", ".join(f"{s}: {float(c):.3f}" for s, c in zip(TIME_SCALES, cov, strict=True))
    print(f"{name}: mean {float(cov.mean()):.3f} ({members}; {time.perf_counter() - t:.0f} s)", flush=True)

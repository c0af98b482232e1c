"""Where the cloth lies above the coverage band at the end of ``fling_slow_hold`` (0.70 m, nominal).

Run: ``python docs/diagnostics/hold_height.py`` (about 2 min on 2 cores). It prints, for xpbd at its
default and for VBD at 8 x 15, each row's highest vertex [mm] (row 0 is the grasped edge), the
fraction of vertices above 15 mm and the peak speed: the diagnosis of the README's slow-hold gap.
"""

import torch

from clothfling.bench_scenes import HANG_Z, grasp_from_mid, motion_suite, run_suite
from clothfling.config import ClothCfg, SimCfg
from clothfling.sim import collapse_padding, make_cloth

cfg = ClothCfg()
motion = [m for m in motion_suite() if m.name == "fling_slow_hold"]
for sim in (SimCfg(), SimCfg(backend="vbd", vbd_iterations=15)):
    lengths = torch.tensor([0.70])
    cloth = make_cloth(cfg, sim, lengths, grasp_from_mid(torch.tensor([[0.0, 0.0, HANG_Z]]), cfg.width))
    run_suite(cloth, motion, cfg.width, 0.5, sim.frame_dt)
    x = collapse_padding(cloth.positions(), cloth.rows, cloth.cols)[0]  # (N, 3) [m]
    rows = int(cloth.rows[0])
    z = x[: rows * cloth.cols, 2].reshape(rows, cloth.cols)  # (R, C) [m]
    speed = cloth.velocities()[0, cloth.active_mask()[0]].norm(dim=-1)  # (N,) [m/s]
    print(sim.backend, "row max z [mm]", [round(1e3 * float(r), 1) for r in z.amax(1)])
    above = float((z > 0.015).float().mean())
    print(f"{sim.backend}: {above:.3f} above 15 mm, max speed {float(speed.max()):.3f} m/s")

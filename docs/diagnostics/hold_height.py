"""VBD 8x15 vs xpbd 16x4, fling_slow_hold on 0.70 m, nominal: where is the cloth above the 15 mm band?"""
import torch
from clothfling.bench_scenes import HANG_Z, grasp_from_mid, motion_suite, run_suite
from clothfling.config import ClothCfg, SimCfg
from clothfling.sim import make_cloth, collapse_padding
cfg = ClothCfg()
mo = [m for m in motion_suite() if m.name == "fling_slow_hold"]
for sim in (SimCfg(), SimCfg(backend="vbd", vbd_iterations=15)):
    lengths = torch.tensor([0.70])
    mid0 = torch.tensor([[0.0, 0.0, HANG_Z]])
    cloth = make_cloth(cfg, sim, lengths, grasp_from_mid(mid0, cfg.width))
    run_suite(cloth, mo, cfg.width, 0.5, sim.frame_dt)
    x = collapse_padding(cloth.positions(), cloth.rows, cloth.cols)[0]
    rows = int(cloth.rows[0]); z = x[: rows * cloth.cols, 2].reshape(rows, cloth.cols)
    v = cloth.velocities()[0, cloth.active_mask()[0]].norm(dim=-1)
    print(sim.backend, "row max z [mm]", [round(1e3 * float(r), 1) for r in z.amax(1)])
    print(sim.backend, "frac > 15 mm", float((z > 0.015).float().mean()), "max speed", float(v.max()), "mean z mm", 1e3 * float(z.mean()))

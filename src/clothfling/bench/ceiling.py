"""``clothfling bench`` section ``speed_ceiling``: how fast the arms can carry the grasped edge forward.

The fling needs speed, and the planar action space holds both tools' orientation and their separation
fixed (``robot.dual_arm``). At a posture q, the fastest forward (world +x) motion of the absolute frame
that the joints allow is a linear programme: maximise v subject to J_a(q) qd_a = (v, 0, v_z, 0, 0, 0)
for both arms a and |qd| <= the model's joint velocity limits, with v_z = 0 (a level swing) or free.
It is an upper bound on any planar DMP's TCP speed at that posture: the acceleration limits, the
time-scaling and the path only take away from it. Solved with scipy's HiGHS at ``start_posture`` over
a grid of the preset's DMP box.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
from scipy.optimize import linprog

from clothfling.config import RobotCfg
from clothfling.presets import env_preset
from clothfling.robot import dual_arm, panda
from clothfling.robot.scene import make_scene

GRID_X = 7
GRID_Z = 5
Z_TOP = 0.7
"""[m] Highest z of the grid: above ~0.7 m the arms leave their reach at the box's front edge."""
MAX_RESIDUAL = 1e-3
"""[m] A grid posture whose IK misses its target by more is unreachable and gets no ceiling."""


def forward_speed_ceiling(jac: np.ndarray, qd_max: np.ndarray, level: bool) -> tuple[float, np.ndarray]:
    """Largest v [m/s] and its joint velocities (14,) for arm Jacobians jac (2, 6, 7) world, limits
    qd_max (7,) [rad/s]; ``level`` holds v_z = 0. Variables: qd of both arms (14), v, v_z."""
    a_eq = np.zeros((12, 16))
    for arm in range(2):
        a_eq[6 * arm : 6 * arm + 6, 7 * arm : 7 * arm + 7] = jac[arm]
        a_eq[6 * arm, 14] = -1.0  # linear x = v
        a_eq[6 * arm + 2, 15] = -1.0  # linear z = v_z
    bounds = [(-m, m) for m in np.tile(qd_max, 2)] + [(None, None), (0.0, 0.0) if level else (None, None)]
    cost = np.zeros(16)
    cost[14] = -1.0
    res = linprog(cost, A_eq=a_eq, b_eq=np.zeros(12), bounds=bounds, method="highs")
    if res.status != 0:
        raise RuntimeError(f"speed ceiling LP failed: {res.message}")
    return float(res.x[14]), res.x[:14]


def ceiling_grid(robot: RobotCfg, xs: np.ndarray, zs: np.ndarray) -> dict:
    """Ceilings (Z, X) [m/s] (None: unreachable) at ``start_posture`` of every (x, z), level and free."""
    cfg = dataclasses.replace(robot, dtype="float64")
    scene = make_scene(cfg)
    qd_max = panda.limits(model=cfg.model).qd_max.numpy()
    out: dict = {"level": [], "free_vz": []}
    for z in zs:
        xz = torch.tensor([[x, z] for x in xs], dtype=torch.float64)  # (X, 2)
        q = dual_arm.start_posture(xz, cfg, scene)  # (X, 14)
        _, jac = dual_arm.arm_poses(q, scene)  # (X, 2, 6, 7)
        _, e_pos, _ = dual_arm.residuals(q[:, None], xz[:, None], scene)  # (X, 1)
        for key, level in (("level", True), ("free_vz", False)):
            reach = e_pos[:, 0] <= MAX_RESIDUAL  # (X,)
            row = [forward_speed_ceiling(j.numpy(), qd_max, level)[0] for j in jac]
            out[key].append([v if ok else None for v, ok in zip(row, reach.tolist(), strict=True)])
    return out


def speed_ceiling_section(opts) -> dict:
    """The forward-speed ceiling over the ``frontier_preset``'s DMP box (module doc)."""
    env = env_preset(opts.frontier_preset)
    (x0, x1), (z0, _) = env.dmp.x_range, env.dmp.z_range
    n_x, n_z = (2, 2) if opts.quick else (GRID_X, GRID_Z)
    xs, zs = np.linspace(x0, x1, n_x), np.linspace(max(z0, 0.2), Z_TOP, n_z)
    grid = ceiling_grid(env.robot, xs, zs)
    best = {k: max(v for row in rows for v in row if v is not None) for k, rows in grid.items()}
    return {
        "preset": opts.frontier_preset,
        "model": env.robot.model,
        "x": xs.tolist(),
        "z": zs.tolist(),
        "ceiling_m_per_s": grid,
        "max_m_per_s": best,
    }

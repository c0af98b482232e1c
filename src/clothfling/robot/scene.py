"""The two-arm scene: base poses, tool offsets, commanded orientation and separation, joint bounds.

Its own module so that both IK modules (``dual_arm``'s tracking and ``dls``'s batched update) import the
type from below them instead of from each other. Frames: ``dual_arm``'s module docstring.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch

from clothfling.config import RobotCfg
from clothfling.robot import panda
from clothfling.robot.so3 import so3_log


@dataclass(frozen=True)
class Scene:
    """Constant transforms of the two-arm scene, as tensors on one device."""

    base_w: torch.Tensor  # (2, 4, 4) base poses in world
    tool: torch.Tensor  # (2, 4, 4) tool offset after each Franka TCP
    rot_w: torch.Tensor  # (3, 3) commanded tool orientation (both arms, absolute frame) in world
    p_rel_w: torch.Tensor  # (3,) [m] commanded p2 - p1 in world
    q_min: torch.Tensor  # (14,) [rad] clamping bounds (limits shrunk by joint_margin)
    q_max: torch.Tensor  # (14,)
    q_rest: torch.Tensor  # (14,) [rad] mirror-symmetric seed posture for cold starts
    chain: torch.Tensor = field(init=False, repr=False)
    """``panda.chain_coefficients(base_w, tool)`` (3, 8, 1, 2, 4, 4): the IK's FK with base and tool folded
    in; derived here, so ``dataclasses.replace(scene, tool=...)`` stays consistent."""

    def __post_init__(self) -> None:
        chain = panda.chain_coefficients(self.base_w.double(), self.tool.double())  # fold in float64
        object.__setattr__(self, "chain", chain.to(self.base_w.dtype))


def _rot_z(angle: float) -> torch.Tensor:
    c, s = math.cos(angle), math.sin(angle)
    return torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)


def _homogeneous(rot: torch.Tensor, pos: tuple[float, float, float]) -> torch.Tensor:
    t = torch.eye(4, dtype=torch.float64)
    t[:3, :3], t[:3, 3] = rot, torch.tensor(pos, dtype=torch.float64)
    return t


def make_scene(cfg: RobotCfg, device: str | torch.device = "cpu") -> Scene:
    """Build the scene tensors for ``cfg`` (in ``cfg.dtype``) on ``device``."""
    dtype = getattr(torch, cfg.dtype)
    base_w = torch.stack(
        [
            _homogeneous(_rot_z(math.pi / 2), (0.0, -cfg.base_y, cfg.base_z)),
            _homogeneous(_rot_z(-math.pi / 2), (0.0, cfg.base_y, cfg.base_z)),
        ]
    )
    tool = torch.stack([torch.eye(4, dtype=torch.float64), _homogeneous(_rot_z(math.pi), (0, 0, 0))])
    # Franka's TCP at the ready pose is diag(1, -1, -1) in its base: down, hand x along base x.
    rot_w = base_w[0, :3, :3] @ torch.diag(torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64))
    lim = panda.limits(dtype=torch.float64, model=cfg.model)
    q_min = (lim.q_min + cfg.joint_margin).repeat(2)
    q_max = (lim.q_max - cfg.joint_margin).repeat(2)
    q_arm = _rest_arm(cfg)
    q_rest = torch.cat([q_arm, panda.mirror(q_arm)])
    return Scene(
        *(x.to(device=device, dtype=dtype) for x in (base_w, tool, rot_w)),
        torch.tensor([0.0, cfg.grip_separation, 0.0], device=device, dtype=dtype),
        q_min.to(device, dtype),
        q_max.to(device, dtype),
        q_rest.to(device, dtype),
    )


def _rest_arm(cfg: RobotCfg) -> torch.Tensor:
    """(7,) arm-1 posture holding the home TCP pose, found from Franka's ready pose (single-arm DLS)."""
    q = torch.tensor(panda.Q_READY, dtype=torch.float64)
    q_ready = q.clone()
    # Arm 1's home TCP in its own base: x_b = base_y - s/2, y_b = -x_w, z_b = z_w - base_z.
    target = torch.tensor(
        [cfg.base_y - cfg.grip_separation / 2, -cfg.home_xz[0], cfg.home_xz[1] - cfg.base_z],
        dtype=torch.float64,
    )
    rot = torch.diag(torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64))
    lim = panda.limits(dtype=torch.float64, model=cfg.model)
    for _ in range(200):
        tcp, jac = panda.pose_and_jacobian(q)
        err = torch.cat([target - tcp[:3, 3], so3_log(rot @ tcp[:3, :3].T)])
        jjt = jac @ jac.T + cfg.ik_damping**2 * torch.eye(6, dtype=torch.float64)
        pinv = jac.T @ torch.linalg.inv(jjt)
        null = torch.eye(7, dtype=torch.float64) - pinv @ jac
        q = q + pinv @ err + null @ (cfg.null_gain * (q_ready - q))
        q = torch.minimum(torch.maximum(q, lim.q_min + cfg.joint_margin), lim.q_max - cfg.joint_margin)
    return q


__all__ = ["Scene", "make_scene"]

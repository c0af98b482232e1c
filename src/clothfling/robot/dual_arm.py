"""Two Pandas as one system: absolute/relative coordinates (paper Eq. 3-4) and cooperative DLS IK.

Frames (top view, world z up out of the page; the fling goes toward +x)::

            world x (fling)
               ^
               |        cloth hangs from the grasped edge between the TCPs
     base 1    |    TCP 1        TCP 2        base 2
      [B1]---->|     o============o     <----[B2]          y_w ->
   y = -base_y   y = -s/2   0   y = +s/2    y = +base_y
     x_b1 = +y_w                             x_b2 = -y_w   (B2 = B1 rotated 180 deg about z)

- World: z = 0 is the table the cloth lands on. Both base origins are at world x = 0 (the rewards'
  ``x_origin``) and height ``base_z`` (a pedestal). Arm 1 holds cloth corner 0 (y = -s/2), arm 2
  corner 1 (y = +s/2), s = ``grip_separation``.
- Tool frames: arm 1's tool is its Franka TCP frame; arm 2's is its TCP frame turned 180 deg about
  the TCP z. At the start pose both tools point down (z_tool = -z_w) with x_tool = +y_w, so in the
  world the two tool frames coincide. The physical 180 deg relative rotation of the grippers (the
  robots face each other) lives in that constant offset, and the commanded relative orientation is
  R_r = I. That keeps kappa_12 ~ 0, where Eq. 3's half-way rotation is smooth and the absolute angular
  velocity (w1 + w2) / 2 of Eq. 4 is exact to first order; at kappa_12 = pi the axis k_12 is undefined.
- Absolute frame: p_a = (p1 + p2) / 2, R_a = R1 exp(log(R1^T R2) / 2) (Eq. 3), commanded at
  (x, 0, z) world with the tool orientation above.
- Relative frame: p_r = p2 - p1 **expressed in the world frame** (so J_r = [-J1, J2] with both
  Jacobians in world), commanded (0, s, 0); R_r = R1^T R2, commanded I.

Every tensor is batched over envs ``E`` (and time ``T``); joint vectors stack arm 1 then arm 2: (E, 14).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from clothfling.config import RobotCfg
from clothfling.robot import panda
from clothfling.robot.dls import Dls
from clothfling.robot.scene import Scene, make_scene
from clothfling.robot.so3 import so3_exp, so3_log


def arm_poses(q: torch.Tensor, scene: Scene) -> tuple[torch.Tensor, torch.Tensor]:
    """q (..., 14) [rad] -> tool poses (..., 2, 4, 4) [m] world and Jacobians (..., 2, 6, 7) world."""
    q2 = q.reshape(q.shape[:-1] + (2, 7))
    return panda.chain_pose_and_jacobian(q2, scene.chain)


def absolute_relative(
    tool_w: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Eq. 3 from tool poses (..., 2, 4, 4): p_a (..., 3), R_a (..., 3, 3), p_r (..., 3) world, R_r."""
    return _absolute_relative(tool_w)[:4]


def _absolute_relative(
    tool_w: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """``absolute_relative`` and log(R_r) (..., 3) [rad] on the way, which ``residuals`` reuses."""
    p1, p2 = tool_w[..., 0, :3, 3], tool_w[..., 1, :3, 3]
    r1, r2 = tool_w[..., 0, :3, :3], tool_w[..., 1, :3, :3]
    r_r = r1.transpose(-1, -2) @ r2
    w_r = so3_log(r_r)
    return (p1 + p2) / 2, r1 @ so3_exp(w_r / 2), p2 - p1, r_r, w_r


def _targets4(p_abs_w: torch.Tensor, scene: Scene) -> torch.Tensor:
    """(..., 4, 3) rows [p_a target, 0, p_r target, 0] of the task error for p_abs_w (..., 3) [m]."""
    zero = torch.zeros_like(p_abs_w)
    return torch.stack([p_abs_w, zero, scene.p_rel_w.expand_as(p_abs_w), zero], -2)


def _abs_target(abs_xz: torch.Tensor) -> torch.Tensor:
    """(..., 2) [m] world x, z -> (..., 3) absolute target (x, 0, z)."""
    return torch.stack([abs_xz[..., 0], torch.zeros_like(abs_xz[..., 0]), abs_xz[..., 1]], -1)


def _check_xz(abs_xz: torch.Tensor, ndim: int, name: str) -> None:
    if abs_xz.ndim != ndim or abs_xz.shape[-1] != 2 or not abs_xz.is_floating_point():
        want = "(E, T, 2)" if ndim == 3 else "(E, 2)"
        raise ValueError(f"{name} must be a float tensor of shape {want} [m]; got {tuple(abs_xz.shape)}")
    if not torch.isfinite(abs_xz).all():
        raise ValueError(f"{name} contains NaN or Inf")


def start_posture(abs_xz: torch.Tensor, cfg: RobotCfg, scene: Scene | None = None) -> torch.Tensor:
    """Joint positions q (E, 14) [rad] holding the absolute frame at abs_xz (E, 2) [m] world.

    Cold start from the mirror-symmetric rest posture, pulled toward it in the null space, so symmetric
    targets give symmetric arms and the same target always gives the same posture.
    """
    _check_xz(abs_xz, 2, "abs_xz")
    scene = scene or make_scene(cfg, abs_xz.device)
    target = _abs_target(abs_xz.to(scene.q_rest.dtype))
    q_rest = scene.q_rest.expand(abs_xz.shape[0], 14)
    target4 = _targets4(target, scene)  # (E, 4, 3)
    dls = Dls(scene, cfg, abs_xz.shape[0])
    q = q_rest.clone()
    with torch.inference_mode():
        for _ in range(cfg.start_iterations):
            q = dls.step(q, target4, q_rest)
    return q.clone()  # a normal tensor again, which callers may update in place


@dataclass
class Tracking:
    """Result of ``track``: joints, where the TCPs went, and how well the targets were met."""

    q: torch.Tensor  # (E, T, 14) [rad] joint trajectory, arm 1 then arm 2
    tcp_w: torch.Tensor  # (E, T, 2, 3) [m] world achieved TCP positions: cloth corner 0 (arm 1), corner 1
    pos_residual: torch.Tensor  # (E, T) [m] max(|p_a error|, |p_r error|)
    rot_residual: torch.Tensor  # (E, T) [rad] max(|R_a error|, |R_r error|) by axis-angle
    scene: Scene | None = None
    """The scene it was tracked in, so a re-timed joint path can get its exact residuals (``residuals``)."""


def residuals(
    q: torch.Tensor, abs_xz: torch.Tensor, scene: Scene
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Exact Eq. 3 residuals of q (E, T, 14) vs abs_xz (E, T, 2): TCPs (E, T, 2, 3), pos (E, T), rot."""
    tool_w = panda.chain_pose(q.reshape(q.shape[:-1] + (2, 7)), scene.chain)  # (E, T, 2, 4, 4)
    p_a, r_a, p_r, _, w_r = _absolute_relative(tool_w)
    e_pos = torch.maximum((_abs_target(abs_xz) - p_a).norm(dim=-1), (scene.p_rel_w - p_r).norm(dim=-1))
    e_rot = torch.maximum(so3_log(scene.rot_w @ r_a.mT).norm(dim=-1), w_r.norm(dim=-1))
    return tool_w[..., :3, 3], e_pos, e_rot


def _track_steps(
    dls: Dls, target4: tuple[torch.Tensor, ...], q_null: torch.Tensor, q_traj: torch.Tensor, iterations: int
) -> None:
    """Fill q_traj (E, T, 14) frame by frame: a constant-velocity prediction from q_null (E, 14), then
    ``iterations`` DLS updates toward target4[t] (E, 4, 3). Inference mode: no autograd bookkeeping."""
    scene = dls.scene
    q, q_prev = q_null, q_null
    with torch.inference_mode():
        for t, target in enumerate(target4):
            q_pred = torch.add(q, q).sub_(q_prev).clamp_(scene.q_min, scene.q_max)  # 2 q - q_prev
            q_prev, q = q, q_pred
            for k in range(iterations):
                q = dls.step(q, target, q_null, q_traj[:, t] if k == iterations - 1 else None)


def track(
    abs_xz: torch.Tensor,
    cfg: RobotCfg,
    q0: torch.Tensor | None = None,
    scene: Scene | None = None,
) -> Tracking:
    """Track an absolute x-z trajectory abs_xz (E, T, 2) [m] world at the control rate, in one call.

    q0 (E, 14) is the posture before step 0 (default: ``start_posture(abs_xz[:, 0])``) and the null-
    space target. Each step starts from the previous solution extrapolated at constant joint velocity,
    then runs ``cfg.ik_iterations`` DLS updates. Returns tensors in ``cfg.dtype`` (float32 by default).
    """
    _check_xz(abs_xz, 3, "abs_xz")
    scene = scene or make_scene(cfg, abs_xz.device)
    target = _abs_target(abs_xz.to(scene.q_rest.dtype))  # (E, T, 3)
    if q0 is None:
        q0 = start_posture(abs_xz[:, 0], cfg, scene)
    elif q0.shape != (abs_xz.shape[0], 14):
        raise ValueError(f"q0 must have shape (E, 14) = ({abs_xz.shape[0]}, 14); got {tuple(q0.shape)}")
    q_null = q0.to(scene.q_rest.dtype)
    target4 = _targets4(target, scene).unbind(1)  # T x (E, 4, 3), built once for all steps
    q_traj = q_null.new_empty(abs_xz.shape[0], abs_xz.shape[1], 14)  # (E, T, 14)
    _track_steps(Dls(scene, cfg, abs_xz.shape[0]), target4, q_null, q_traj, cfg.ik_iterations)
    tcp_w, e_pos, e_rot = residuals(q_traj, abs_xz.to(q_traj.dtype), scene)
    return Tracking(q_traj, tcp_w, e_pos, e_rot, scene)

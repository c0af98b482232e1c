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

import math
from dataclasses import dataclass, field

import torch

from clothfling.config import RobotCfg
from clothfling.robot import panda

_SKEW_IDX = torch.tensor([7, 2, 3])
"""Flat indices of (2, 1), (0, 2), (1, 0) in a 3x3 matrix: the axis of a skew-symmetric part."""


def so3_log(r: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) -> axis-angle vectors (..., 3) [rad], for angles below pi."""
    # (r - r^T) at (2, 1), (0, 2), (1, 0): one subtraction and one gather instead of six slices.
    v = (r - r.mT).flatten(-2)[..., _SKEW_IDX.to(r.device)]  # (..., 3)
    s2 = v.norm(dim=-1, keepdim=True)  # 2 sin(theta)
    c2 = r.diagonal(dim1=-2, dim2=-1).sum(-1, keepdim=True) - 1.0  # 2 cos(theta)
    theta = torch.atan2(s2, c2)
    # theta / (2 sin theta) -> 1/2 as theta -> 0; the tiny floor keeps the division finite.
    return v * torch.where(s2 > 1e-9, theta / s2.clamp_min(1e-12), 0.5)


def so3_exp(w: torch.Tensor) -> torch.Tensor:
    """Axis-angle vectors (..., 3) [rad] -> rotation matrices (..., 3, 3) (Rodrigues)."""
    theta = w.norm(dim=-1, keepdim=True)[..., None]  # (..., 1, 1)
    zero = torch.zeros_like(w[..., 0])
    k = torch.stack(
        [zero, -w[..., 2], w[..., 1], w[..., 2], zero, -w[..., 0], -w[..., 1], w[..., 0], zero], -1
    ).reshape(w.shape[:-1] + (3, 3))
    small = theta < 1e-6
    a = torch.where(small, 1.0 - theta**2 / 6, theta.sin() / theta.clamp_min(1e-12))
    b = torch.where(small, 0.5 - theta**2 / 24, (1.0 - theta.cos()) / (theta**2).clamp_min(1e-24))
    eye = torch.eye(3, dtype=w.dtype, device=w.device)
    return eye + a * k + b * (k @ k)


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


def arm_poses(q: torch.Tensor, scene: Scene) -> tuple[torch.Tensor, torch.Tensor]:
    """q (..., 14) [rad] -> tool poses (..., 2, 4, 4) [m] world and Jacobians (..., 2, 6, 7) world."""
    q2 = q.reshape(q.shape[:-1] + (2, 7))
    return panda.chain_pose_and_jacobian(q2, scene.chain)


def absolute_relative(
    tool_w: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Eq. 3 from tool poses (..., 2, 4, 4): p_a (..., 3), R_a (..., 3, 3), p_r (..., 3) world, R_r."""
    p1, p2 = tool_w[..., 0, :3, 3], tool_w[..., 1, :3, 3]
    r1, r2 = tool_w[..., 0, :3, :3], tool_w[..., 1, :3, :3]
    r_r = r1.transpose(-1, -2) @ r2
    return (p1 + p2) / 2, r1 @ so3_exp(so3_log(r_r) / 2), p2 - p1, r_r


def _task_error(tool_w: torch.Tensor, p_abs_w: torch.Tensor, scene: Scene) -> torch.Tensor:
    """(E, 12) error [e_a (pos, rot); e_r (pos, rot)] in world, matching the rows of Eq. 4's J.

    Rotation parts: e_a = (log(R_d R1^T) + log(R_d R2^T)) / 2, equal to log(R_d R_a^T) to first order in
    kappa_12 (which the tool frames keep ~0), and e_r = log(R1 R2^T) (drives w2 - w1 so that R_r -> I).
    """
    return _task_error4(tool_w, _targets4(p_abs_w, scene), scene).flatten(1)


def _targets4(p_abs_w: torch.Tensor, scene: Scene) -> torch.Tensor:
    """(..., 4, 3) rows [p_a target, 0, p_r target, 0] of the task error for p_abs_w (..., 3) [m]."""
    zero = torch.zeros_like(p_abs_w)
    return torch.stack([p_abs_w, zero, scene.p_rel_w.expand_as(p_abs_w), zero], -2)


# Rows of (E, 5, 3) [p1; p2; -e_1; -e_2; -e_r] -> (E, 4, 3) [p_a; -e_a; p_r; -e_r] (see _task_error4).
_MIX = torch.tensor(
    [[0.5, 0.5, 0, 0, 0], [0, 0, 0.5, 0.5, 0], [-1.0, 1.0, 0, 0, 0], [0, 0, 0, 0, 1.0]], dtype=torch.float64
)
_MIX_CACHE: dict[tuple[torch.device, torch.dtype], torch.Tensor] = {}


def _mix(like: torch.Tensor) -> torch.Tensor:
    key = (like.device, like.dtype)
    if key not in _MIX_CACHE:
        _MIX_CACHE[key] = _MIX.to(like.device, like.dtype)
    return _MIX_CACHE[key]


def _task_error4(tool_w: torch.Tensor, target4: torch.Tensor, scene: Scene) -> torch.Tensor:
    """``_task_error`` as (E, 4, 3) blocks, from targets4 (E, 4, 3) of ``_targets4``, in ~12 ops.

    log(R_d Ri^T) = -log(Ri R_d^T), log(R1 R2^T) = -log(R2 R1^T): the three products are one bmm.
    """
    e = tool_w.shape[0]
    r = tool_w[:, :, :3, :3]  # (E, 2, 3, 3)
    lhs = torch.cat([r, r[:, 1:]], 1).reshape(-1, 3, 3)  # (3E, 3, 3): R1, R2, R2
    rhs = torch.cat([scene.rot_w.mT.expand(e, 2, 3, 3), r[:, :1].mT], 1).reshape(-1, 3, 3)  # R_d^T, R1^T
    w = so3_log(torch.bmm(lhs, rhs)).reshape(e, 3, 3)  # (E, 3, 3): -e_1, -e_2, -e_r
    x = torch.cat([tool_w[:, :, :3, 3], w], 1)  # (E, 5, 3)
    return target4 - torch.nn.functional.linear(x.mT, _mix(x)).mT  # (E, 4, 3): one mm, no broadcast bmm


def _stacked_jacobian(jac_w: torch.Tensor) -> torch.Tensor:
    """Eq. 4: (E, 2, 6, 7) per-arm world Jacobians -> J = [[J1/2, J2/2], [-J1, J2]] (E, 12, 14)."""
    e = jac_w.shape[0]
    both = jac_w.transpose(1, 2).reshape(e, 1, 6, 14)  # (E, 1, 6, 14) rows [J1 | J2]
    return (both * _jac_weights(jac_w)).reshape(e, 12, 14)


_JW_CACHE: dict[tuple[torch.device, torch.dtype], torch.Tensor] = {}


def _jac_weights(like: torch.Tensor) -> torch.Tensor:
    """(2, 1, 14) column weights of Eq. 4's block rows: [1/2 .. 1/2] and [-1 .. -1, 1 .. 1]."""
    key = (like.device, like.dtype)
    if key not in _JW_CACHE:
        w = torch.tensor([[0.5] * 14, [-1.0] * 7 + [1.0] * 7], dtype=like.dtype, device=like.device)
        _JW_CACHE[key] = w[:, None]
    return _JW_CACHE[key]


def _clip(err: torch.Tensor, limit: float) -> torch.Tensor:
    """Scale each 3-vector block of err (E, 12) down to norm <= limit (step-size control for DLS)."""
    return _clip4(err.reshape(err.shape[0], 4, 3), limit).reshape_as(err)


def _clip4(e: torch.Tensor, limit: float) -> torch.Tensor:
    """``_clip`` of (E, 4, 3) blocks."""
    return e * (limit / e.norm(dim=-1, keepdim=True).clamp_min(limit))


def dls_step(
    q: torch.Tensor, p_abs_w: torch.Tensor, q_null: torch.Tensor, scene: Scene, cfg: RobotCfg
) -> torch.Tensor:
    """One damped-least-squares update of q (E, 14) toward the absolute target p_abs_w (E, 3) [m].

    dq = J^T A^-1 (e - J k (q_null - q)) + k (q_null - q), A = J J^T + lambda^2 I (the null-space
    projection (I - J^T A^-1 J) folded into one right-hand side), then clamped to the joint limits.
    """
    return _dls_step4(q, _targets4(p_abs_w, scene), q_null, scene, cfg)


def _dls_step4(
    q: torch.Tensor, target4: torch.Tensor, q_null: torch.Tensor, scene: Scene, cfg: RobotCfg
) -> torch.Tensor:
    """``dls_step`` with the targets as (E, 4, 3) ``_targets4`` rows (what ``track`` builds once).

    A is SPD (lambda > 0), so a Cholesky solve replaces the LU one (about half its cost at 12 x 12).
    """
    tool_w, jac_w = arm_poses(q, scene)
    jac = _stacked_jacobian(jac_w)  # (E, 12, 14)
    err = _clip4(_task_error4(tool_w, target4, scene), cfg.ik_step_clip).reshape(-1, 12, 1)  # (E, 12, 1)
    pull = (cfg.null_gain * (q_null - q)).unsqueeze(-1)  # (E, 14, 1)
    damp = _damping(cfg.ik_damping, q)  # (12, 12)
    a = torch.baddbmm(damp, jac, jac.mT)  # (E, 12, 12)
    rhs = torch.baddbmm(err, jac, pull, alpha=-1.0)  # (E, 12, 1)
    if cfg.ik_damping > 0:
        x = torch.cholesky_solve(rhs, torch.linalg.cholesky_ex(a)[0])  # (E, 12, 1)
    else:
        x = torch.linalg.solve(a, rhs)
    q_new = torch.baddbmm(q.unsqueeze(-1) + pull, jac.mT, x).squeeze(-1)  # (E, 14)
    return torch.clamp(q_new, scene.q_min, scene.q_max)


_DAMP_CACHE: dict[tuple[float, torch.device, torch.dtype], torch.Tensor] = {}


def _damping(lam: float, like: torch.Tensor) -> torch.Tensor:
    """lambda^2 I (12, 12), cached: one tensor fewer to build per IK step."""
    key = (lam, like.device, like.dtype)
    if key not in _DAMP_CACHE:
        _DAMP_CACHE[key] = lam**2 * torch.eye(12, dtype=like.dtype, device=like.device)
    return _DAMP_CACHE[key]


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
    q = q_rest.clone()
    target4 = _targets4(target, scene)  # (E, 4, 3)
    for _ in range(cfg.start_iterations):
        q = _dls_step4(q, target4, q_rest, scene, cfg)
    return q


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
    p_a, r_a, p_r, r_r = absolute_relative(tool_w)
    e_pos = torch.maximum((_abs_target(abs_xz) - p_a).norm(dim=-1), (scene.p_rel_w - p_r).norm(dim=-1))
    e_rot = torch.maximum(so3_log(scene.rot_w @ r_a.mT).norm(dim=-1), so3_log(r_r).norm(dim=-1))
    return tool_w[..., :3, 3], e_pos, e_rot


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
    q, q_prev = q_null, q_null
    target4 = _targets4(target, scene).unbind(1)  # T x (E, 4, 3), built once for all steps
    out = []
    for t in range(abs_xz.shape[1]):
        q_pred = torch.clamp(2 * q - q_prev, scene.q_min, scene.q_max)
        q_prev, q = q, q_pred
        for _ in range(cfg.ik_iterations):
            q = _dls_step4(q, target4[t], q_null, scene, cfg)
        out.append(q)
    q_traj = torch.stack(out, 1)  # (E, T, 14)
    tcp_w, e_pos, e_rot = residuals(q_traj, abs_xz.to(q_traj.dtype), scene)
    return Tracking(q_traj, tcp_w, e_pos, e_rot, scene)

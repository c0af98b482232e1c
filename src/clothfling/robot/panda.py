"""Franka Emika Panda: batched forward kinematics, geometric Jacobian and limits, in PyTorch.

Written from Franka's published modified (Craig) DH table; no asset files. Frame ``i`` (1..7) is joint
``i``'s frame, whose z axis is that joint's axis. The flange adds d = 0.107 m, the hand is rotated
-pi/4 about the flange z, and the TCP (between the fingertips) lies 0.1034 m further along the hand z.

Why hand-written instead of pytorch_kinematics or Newton's articulation FK: the model is eight
constant-coefficient transforms. Writing each as ``C0 + cos(q) C1 + sin(q) C2`` builds all of them in
one einsum, so FK plus Jacobian is ~20 tensor ops for any batch, on cpu or cuda. pytorch_kinematics
needs a URDF and walks a frame tree in Python per call; Newton's FK runs as single-threaded Warp
kernels on the CPU and hands back maximal coordinates we would still have to differentiate. Inside
the IK loop (hundreds of sequential calls per episode) the op count is what costs.

Every function takes joint angles of shape ``(..., 7)`` [rad] and is batched over the leading dims.
Optional ``base`` (..., 4, 4) and ``tool`` (..., 4, 4) transforms are broadcast against them, so a
dual-arm caller can get both arms' poses straight in the world frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

# Modified DH, joints 1..7 then the flange: a_{i-1} [m], d_i [m], alpha_{i-1} [rad].
DH_A = (0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088, 0.0)
DH_D = (0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0, 0.107)
DH_ALPHA = (0.0, -math.pi / 2, math.pi / 2, math.pi / 2, -math.pi / 2, math.pi / 2, math.pi / 2, 0.0)
HAND_ANGLE = -math.pi / 4
"""Hand rotation about the flange z [rad]."""
TCP_OFFSET = 0.1034
"""TCP distance from the flange along the hand z [m]."""

Q_READY = (0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4)
"""Franka's ready pose [rad]; TCP at ~(0.307, 0, 0.487) m in the base frame, pointing down."""
Q_MIN = (-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973)
Q_MAX = (2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973)
QD_MAX = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)
QDD_MAX = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)
JERK_MAX = (7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0)
CART_SPEED_MAX = 1.7
"""TCP translation speed limit [m/s]."""
CART_ACC_MAX = 13.0
"""TCP translation acceleration limit [m/s^2]."""
CART_JERK_MAX = 6500.0
"""TCP translation jerk limit [m/s^3]."""

# Franka Research 3 (Franka's FR3 control-parameter docs; same kinematics, other limits). Its joint
# velocity limit also shrinks near the position limits (libfranka computeUpperLimitsJointVelocity);
# the constant table here is its upper bound.
FR3_Q_MIN = (-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159)
FR3_Q_MAX = (2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159)
FR3_QD_MAX = (2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26)
FR3_QDD_MAX = (10.0,) * 7
FR3_JERK_MAX = (5000.0,) * 7
FR3_CART = (3.0, 9.0, 4500.0)
"""FR3 TCP translation speed [m/s], acceleration [m/s^2] and jerk [m/s^3] limits."""

MODELS = ("panda", "fr3")
_TABLES = {
    "panda": (Q_MIN, Q_MAX, QD_MAX, QDD_MAX, JERK_MAX, (CART_SPEED_MAX, CART_ACC_MAX, CART_JERK_MAX)),
    "fr3": (FR3_Q_MIN, FR3_Q_MAX, FR3_QD_MAX, FR3_QDD_MAX, FR3_JERK_MAX, FR3_CART),
}

MIRROR_SIGN = (-1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0)
MIRROR_OFFSET = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -2 * HAND_ANGLE)


@dataclass(frozen=True)
class Limits:
    """One arm's published limits: joints as (7,) tensors, the TCP's translation as floats."""

    q_min: torch.Tensor  # (7,) [rad]
    q_max: torch.Tensor  # (7,) [rad]
    qd_max: torch.Tensor  # (7,) [rad/s]
    qdd_max: torch.Tensor  # (7,) [rad/s^2]
    jerk_max: torch.Tensor  # (7,) [rad/s^3]
    cart_speed_max: float = CART_SPEED_MAX  # [m/s]
    cart_acc_max: float = CART_ACC_MAX  # [m/s^2]
    cart_jerk_max: float = CART_JERK_MAX  # [m/s^3]
    model: str = "panda"


def limits(
    device: str | torch.device = "cpu", dtype: torch.dtype = torch.float64, model: str = "panda"
) -> Limits:
    """The published limits of ``model`` ("panda" or "fr3") on ``device``."""
    if model not in _TABLES:
        raise ValueError(f"robot model = {model!r} is not known; choose one of {', '.join(MODELS)}")
    *joints, cart = _TABLES[model]
    return Limits(*(torch.tensor(x, device=device, dtype=dtype) for x in joints), *cart, model=model)


def _dh_coefficients(device: torch.device, dtype: torch.dtype) -> torch.Tensor:
    """(3, 8, 4, 4) constants C0, C1, C2 with T_i(theta) = C0 + cos(theta) C1 + sin(theta) C2.

    Craig's T = RotX(alpha) TransX(a) RotZ(theta) TransZ(d) is affine in (cos theta, sin theta).
    """
    a = torch.tensor(DH_A, dtype=torch.float64)
    d = torch.tensor(DH_D, dtype=torch.float64)
    ca, sa = (
        torch.cos(torch.tensor(DH_ALPHA, dtype=torch.float64)),
        torch.sin(torch.tensor(DH_ALPHA, dtype=torch.float64)),
    )
    c = torch.zeros(3, 8, 4, 4, dtype=torch.float64)
    c[0, :, 0, 3], c[0, :, 1, 2], c[0, :, 1, 3] = a, -sa, -d * sa
    c[0, :, 2, 2], c[0, :, 2, 3], c[0, :, 3, 3] = ca, d * ca, 1.0
    c[0, 7, 2, 3] += TCP_OFFSET  # flange row: alpha = 0, so the TCP offset adds along z
    c[1, :, 0, 0], c[1, :, 1, 1], c[1, :, 2, 1] = 1.0, ca, sa  # cos(theta) terms
    c[2, :, 0, 1], c[2, :, 1, 0], c[2, :, 2, 0] = -1.0, ca, sa  # sin(theta) terms
    return c.to(device=device, dtype=dtype)


_COEF_CACHE: dict[tuple[torch.device, torch.dtype], torch.Tensor] = {}


def _coefficients(device: torch.device, dtype: torch.dtype) -> torch.Tensor:
    key = (device, dtype)
    if key not in _COEF_CACHE:
        _COEF_CACHE[key] = _dh_coefficients(device, dtype)
    return _COEF_CACHE[key]


def _check_q(q: torch.Tensor) -> None:
    if q.ndim < 1 or q.shape[-1] != 7:
        raise ValueError(f"q must have shape (..., 7) [rad]; got {tuple(q.shape)}")
    if not q.is_floating_point():
        raise ValueError(f"q must be a floating-point tensor; got {q.dtype}")


def frames(
    q: torch.Tensor, base: torch.Tensor | None = None, tool: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Joint frames (..., 7, 4, 4) and the TCP pose (..., 4, 4), in the base frame (or ``base @ ...``).

    ``tool`` (..., 4, 4) is an extra transform after the TCP (e.g. a rotation about the TCP z).
    """
    _check_q(q)
    coef = _coefficients(q.device, q.dtype)  # (3, 8, 1.., 4, 4)
    theta = torch.cat([q, q.new_full(q.shape[:-1] + (1,), HAND_ANGLE)], -1).movedim(-1, 0)  # (8, ...)
    c, s = theta.cos()[..., None, None], theta.sin()[..., None, None]
    cshape = (3, 8) + (1,) * (q.ndim - 1) + (4, 4)
    coef = coef.reshape(cshape)
    # (8, ..., 4, 4), joint-major so each slice is contiguous for the matmul chain.
    local = coef[0] + c * coef[1] + s * coef[2]
    t = local[0] if base is None else base @ local[0]
    joint = [t]
    for i in range(1, 8):
        t = t @ local[i]
        joint.append(t)
    tcp = joint.pop() if tool is None else joint.pop() @ tool
    return torch.stack(joint, -3), tcp


def _jacobian_from_frames(joint: torch.Tensor, tcp: torch.Tensor) -> torch.Tensor:
    """(..., 6, 7) geometric Jacobian [v; omega] at the TCP point, in the frames' reference frame."""
    z = joint[..., :3, 2]  # (..., 7, 3) joint axes
    r = tcp[..., None, :3, 3] - joint[..., :3, 3]  # (..., 7, 3) joint origin -> TCP
    return torch.cat([torch.linalg.cross(z, r, dim=-1), z], -1).transpose(-1, -2)


def chain_coefficients(base: torch.Tensor, tool: torch.Tensor) -> torch.Tensor:
    """Constants (3, 8, 1, B, 4, 4) for ``chain_pose_and_jacobian`` of B arms (base, tool (B, 4, 4)).

    Rows 0-6 are joints 1-7, with ``base`` folded into joint 1 (base @ T_1 is affine in cos, sin too);
    row 7 is joint 7 with the constant flange, hand and ``tool`` transforms folded in, giving the TCP.
    """
    coef = _coefficients(base.device, base.dtype)  # (3, 8, 4, 4)
    c, s = math.cos(HAND_ANGLE), math.sin(HAND_ANGLE)
    end = (coef[0, 7] + c * coef[1, 7] + s * coef[2, 7]) @ tool  # (B, 4, 4)
    out = coef[:, :7, None].expand(3, 7, base.shape[0], 4, 4)  # (3, 7, B, 4, 4)
    out = torch.cat([out, (coef[:, 6, None] @ end)[:, None]], 1).clone()  # (3, 8, B, 4, 4)
    out[:, 0] = base @ coef[:, 0, None]
    return out.unsqueeze(2).contiguous()


def _chain(q: torch.Tensor, coef: torch.Tensor) -> list[torch.Tensor]:
    """Joint frames 1-7 and the TCP, (N, 4, 4) each, of q (..., B, 7). N = prod(...) B."""
    b = q.shape[-2]
    theta = q.reshape(-1, b, 7).movedim(-1, 0)[..., None, None]  # (7, E, B, 1, 1)
    theta = torch.cat([theta, theta[6:]], 0)  # (8, E, B, 1, 1)
    local = torch.addcmul(coef[0], theta.cos(), coef[1]).addcmul_(theta.sin(), coef[2])  # (8, E, B, 4, 4)
    local = local.reshape(8, -1, 4, 4)  # (8, N, 4, 4)
    t = local[0]
    joint = [t]
    for i in range(1, 7):
        t = torch.bmm(t, local[i])
        joint.append(t)
    joint.append(torch.bmm(joint[5], local[7]))  # TCP: frame 6 @ (T_7 @ flange, hand, tool)
    return joint


def _affine_mul(t: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
    """Products of the affine rows t, m (3, 4, B, N) (bottom rows [0 0 0 1] implied) -> (3, 4, B, N).

    Entry (i, j) sums t[i, k] m[k, j] over k = 0..2 in ``bmm``'s order, then adds t[i, 3] where j = 3
    (the implied row's 1; its 0s add nothing).
    """
    out = t[:, 0:1] * m[0:1]
    out.addcmul_(t[:, 1:2], m[1:2]).addcmul_(t[:, 2:3], m[2:3])
    out[:, 3] += t[:, 3]
    return out


def chain_pose(q: torch.Tensor, coef: torch.Tensor) -> torch.Tensor:
    """TCP poses (..., B, 4, 4) of q (..., B, 7) from ``chain_coefficients``: FK only, no Jacobian.

    For long batches (whole trajectories: the residuals of ``dual_arm.track`` and of the time-scaling's
    re-timed paths, N ~ 40,000 chains). Structure of arrays: each matrix entry is a contiguous (B, N)
    plane, so a product of the chain is four wide elementwise ops on the 3 x 4 affine part instead of a
    ``bmm`` over N tiny 4 x 4 matrices (~5x faster at N = 38,400 on one core). Same products in the same
    order as ``_chain``, so the poses agree to float rounding (tests/robot/test_dual_arm.py).
    """
    lead, b = q.shape[:-2], q.shape[-2]
    theta = q.reshape(-1, b, 7).permute(2, 1, 0)  # (7, B, N)
    theta = torch.cat([theta, theta[6:]], 0)[:, None, None]  # (8, 1, 1, B, N)
    k = coef[:, :, 0, :, :3].permute(0, 1, 3, 4, 2).unsqueeze(-1)  # (3, 8, 3, 4, B, 1) affine rows
    local = torch.addcmul(k[0], theta.cos(), k[1]).addcmul_(theta.sin(), k[2])  # (8, 3, 4, B, N)
    t = local[0]
    for i in (1, 2, 3, 4, 5, 7):  # frames 2-6, then T_7 with flange, hand and tool: the TCP
        t = _affine_mul(t, local[i])
    bottom = t.new_zeros(1, 4, *t.shape[2:])  # (1, 4, B, N)
    bottom[0, 3] = 1.0
    pose = torch.cat([t, bottom], 0).permute(3, 2, 0, 1)  # (N, B, 4, 4)
    return pose.reshape(lead + (b, 4, 4))


def chain_pose_and_jacobian(q: torch.Tensor, coef: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``pose_and_jacobian(q, base, tool)`` for q (..., B, 7) from ``chain_coefficients(base, tool)``.

    The IK loop's hot path: plain 3-D ``bmm`` on contiguous (N, 4, 4) slices (a broadcast 4-D matmul
    costs ~4x in reshapes and copies at these sizes) and no separate base or tool products.
    """
    lead, b = q.shape[:-2], q.shape[-2]
    joint = _chain(q, coef)  # 8 x (N, 4, 4)
    tcp = joint.pop()  # (N, 4, 4)
    cols = torch.stack(joint, 1)[..., :3, 2:]  # (N, 7, 3, 2): joint axis z, origin
    z = cols[..., 0]  # (N, 7, 3)
    lin = torch.linalg.cross(z, tcp[:, None, :3, 3] - cols[..., 1], dim=-1)  # (N, 7, 3)
    jac = torch.cat([lin, z], -1).transpose(-1, -2)  # (N, 6, 7)
    return tcp.reshape(lead + (b, 4, 4)), jac.reshape(lead + (b, 6, 7))


def tcp_pose(
    q: torch.Tensor, base: torch.Tensor | None = None, tool: torch.Tensor | None = None
) -> torch.Tensor:
    """q (E, 7) [rad] -> (E, 4, 4) TCP pose [m] in the arm's base frame (or the frame of ``base``)."""
    return frames(q, base, tool)[1]


def jacobian(q: torch.Tensor, base: torch.Tensor | None = None) -> torch.Tensor:
    """q (E, 7) [rad] -> (E, 6, 7) geometric Jacobian of the TCP, rows [v (m/s); omega (rad/s)]."""
    return _jacobian_from_frames(*frames(q, base))


def pose_and_jacobian(
    q: torch.Tensor, base: torch.Tensor | None = None, tool: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """TCP pose (..., 4, 4) and Jacobian (..., 6, 7) from one FK pass (what the IK loop calls)."""
    joint, tcp = frames(q, base, tool)
    return tcp, _jacobian_from_frames(joint, tcp)


def mirror(q: torch.Tensor) -> torch.Tensor:
    """Joint angles (..., 7) of the arm reflected across its base x-z plane (y -> -y).

    tcp_pose(mirror(q)) = M tcp_pose(q) M with M = diag(1, -1, 1, 1): the twisting joints 1, 3, 5, 7
    flip sign, and joint 7 is shifted so that the -pi/4 hand offset is reflected too.
    """
    _check_q(q)
    sign = q.new_tensor(MIRROR_SIGN)
    return q * sign + q.new_tensor(MIRROR_OFFSET)


__all__ = [
    "CART_ACC_MAX",
    "CART_JERK_MAX",
    "CART_SPEED_MAX",
    "MODELS",
    "Limits",
    "Q_READY",
    "chain_coefficients",
    "chain_pose",
    "chain_pose_and_jacobian",
    "frames",
    "jacobian",
    "limits",
    "mirror",
    "pose_and_jacobian",
    "tcp_pose",
]

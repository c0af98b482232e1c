"""The one limit checker: the worst use of each Panda or FR3 limit along a trajectory, and where.

``robot.feasibility`` feeds it 120 Hz finite differences of a tracked placement (the env's
check); ``clothfling.export`` feeds it the analytic derivatives of the 1 kHz spline (the robot files).
Both get the same ratios, margins, arms, joints and sample indices.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from clothfling.robot import panda

LIMIT_KINDS = ("q", "qd", "qdd", "jerk", "cart_speed", "cart_acc")
"""Limits checked, in report order: joint position, velocity, acceleration, jerk; TCP speed, acceleration."""


@dataclass
class Worst:
    """The sample of one trajectory that uses one limit the most, per env (all (E,))."""

    ratio: torch.Tensor  # |value| / limit; for q: |q - mid| / half-range (1 at the nearer bound)
    margin: torch.Tensor  # limit - |value| [unit of the kind]; for q the distance inside the bound
    value: torch.Tensor  # the value there [rad, rad/s, ..., m/s, m/s^2]
    limit: torch.Tensor  # the limit there (for q: the nearer bound)
    sample: torch.Tensor  # int64 index into the checked array's time axis
    arm: torch.Tensor  # int64 0 (arm 1) or 1 (arm 2)
    joint: torch.Tensor  # int64 0..6, or -1 for the TCP (Cartesian kinds)
    first_over: torch.Tensor  # int64 first sample with any ratio > 1 (where a robot aborts), -1 if none


def _worst(ratio: torch.Tensor, value: torch.Tensor, scale: torch.Tensor) -> Worst:
    """Worst sample of ratio (E, T, 2, K) (K = 7 joints or 1 TCP); value like ratio, scale (the limit)
    broadcastable to it; margin = scale (1 - ratio). T = 0 (too short for that difference) gives zeros.

    The entries at the worst sample are read through broadcast views: nothing is materialised at ratio's
    size for one element per env.
    """
    e, t, _, k = ratio.shape
    if t == 0:
        ratio, value = ratio.new_zeros(e, 1, 2, k), value.new_zeros(e, 1, 2, k)
    r, i = ratio.flatten(1).max(1)  # (E,)
    sample, rest = i // (2 * k), i % (2 * k)
    arm, joint = rest // k, rest % k
    where = (torch.arange(e, device=i.device), sample, arm, joint)

    def at(x):  # (E,) the entry of x (broadcast to ratio's shape) at the worst sample
        return x.expand(ratio.shape)[where]

    over = (ratio > 1.0).flatten(2).any(2)  # (E, T)
    first = torch.where(over.any(1), over.long().argmax(1), torch.full_like(i, -1))  # (E,)
    bound = at(scale)
    joint = joint if k > 1 else torch.full_like(i, -1)
    return Worst(r, bound * (1 - r), at(value), bound, sample, arm, joint, first)


def position_use(q: torch.Tensor, lim: panda.Limits) -> Worst:
    """The worst joint position of q (E, T, 14) [rad]: ratio |q - mid| / half-range; limit: nearer bound."""
    mid, half = (lim.q_max + lim.q_min) / 2, (lim.q_max - lim.q_min) / 2  # (7,)
    q2 = q.reshape(q.shape[:2] + (2, 7))  # (E, T, 2, 7)
    w = _worst((q2 - mid).abs() / half, q2, half)
    j = w.joint
    w.limit = mid[j] + half[j] * torch.sign(w.value - mid[j])  # the same ops as on the whole array
    return w


def rate_use(x: torch.Tensor, table: torch.Tensor) -> Worst:
    """The worst of a joint derivative x (E, T_k, 14) against its (7,) table (qd, qdd or jerk)."""
    x2 = x.reshape(x.shape[:2] + (2, 7))  # (E, T_k, 2, 7)
    return _worst(x2.abs() / table, x2, table)


def limit_use(
    q: torch.Tensor,
    qd: torch.Tensor,
    qdd: torch.Tensor,
    jerk: torch.Tensor,
    tcp_vel_w: torch.Tensor,
    tcp_acc_w: torch.Tensor,
    lim: panda.Limits,
) -> dict[str, Worst]:
    """The worst sample of each of ``LIMIT_KINDS``: the one checker of the env (120 Hz finite
    differences, ``feasibility``) and the export (1 kHz spline derivatives, ``clothfling.export``).

    q, qd, qdd, jerk: (E, T_k, 14) [rad, rad/s, rad/s^2, rad/s^3], arm 1 then arm 2, each with its own
    T_k; tcp_vel_w, tcp_acc_w: (E, T_k, 2, 3) [m/s, m/s^2] TCP translation derivatives in the world.
    """
    out = {"q": position_use(q, lim)}
    for name, x, table in (("qd", qd, lim.qd_max), ("qdd", qdd, lim.qdd_max), ("jerk", jerk, lim.jerk_max)):
        out[name] = rate_use(x, table)
    cart = (("cart_speed", tcp_vel_w, lim.cart_speed_max), ("cart_acc", tcp_acc_w, lim.cart_acc_max))
    for name, x, bound in cart:
        n = x.norm(dim=-1, keepdim=True)  # (E, T_k, 2, 1)
        b = x.new_tensor([bound])
        out[name] = _worst(n / b, n, b)
    return out


__all__ = ["LIMIT_KINDS", "Worst", "limit_use", "position_use", "rate_use"]

"""Can two Pandas (or FR3s) run a tracked placement? Joint and Cartesian limits at the control rate,
and safety.

``feasibility`` takes a ``dual_arm.track`` result and checks it against a model's tables
(``panda.limits``: "panda" or "fr3") through the one limit checker ``robot.limits.limit_use``, which
the 1 kHz export uses too, and against the paper's safety monitor (gripper distance band, height).
Every tensor is batched over envs ``E``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from clothfling.config import RobotCfg
from clothfling.robot import panda
from clothfling.robot.dual_arm import Tracking
from clothfling.robot.limits import LIMIT_KINDS, Worst, limit_use, position_use, rate_use


@dataclass
class Feasibility:
    """Per-env (E,) checks of a tracked trajectory; ratios are max |value| / limit (<= 1 is fine)."""

    q_excess: torch.Tensor  # (E,) [rad] worst excursion beyond the position limits (<= 0 is fine)
    qd_ratio: torch.Tensor  # (E,) joint velocity / limit
    qdd_ratio: torch.Tensor  # (E,) joint acceleration / limit
    jerk_ratio: torch.Tensor  # (E,) joint jerk / limit
    cart_speed_ratio: torch.Tensor  # (E,) TCP speed / limit (Panda 1.7 m/s)
    cart_acc_ratio: torch.Tensor  # (E,) TCP acceleration / limit (Panda 13 m/s^2)
    max_pos_residual: torch.Tensor  # (E,) [m]
    max_rot_residual: torch.Tensor  # (E,) [rad]
    distance_ok: torch.Tensor  # (E,) bool: TCP distance inside the band at every step
    height_ok: torch.Tensor  # (E,) bool: both TCPs at or above the minimum height at every step
    limits_ok: torch.Tensor  # (E,) bool: q, qd, qdd, jerk and Cartesian limits all met
    residual_ok: torch.Tensor  # (E,) bool: tracking residuals within RobotCfg tolerances
    worst: dict[str, Worst] = field(default_factory=dict)
    """Where each limit is used the most (``limit_use``; sample k of an order-n difference is frame k + n)."""

    @property
    def safe(self) -> torch.Tensor:
        """(E,) bool: the paper's per-step safety monitor (distance band and height)."""
        return self.distance_ok & self.height_ok

    @property
    def feasible(self) -> torch.Tensor:
        """(E,) bool: executable on the real robots as tracked (limits, residuals and safety)."""
        return self.limits_ok & self.residual_ok & self.safe


def feasibility(
    tr: Tracking,
    cfg: RobotCfg,
    distance_band: tuple[float, float],
    min_height: float,
    dt: float = 1.0 / 120.0,
    model: str | None = None,
) -> Feasibility:
    """Check a ``track`` result against ``model``'s limits ("panda" or "fr3"; None: ``cfg.model``, the
    robot the env is set up for) and the safety rules.

    Derivatives are backward finite differences at the control rate ``dt`` [s] inside the trajectory
    (the state before step 0 is not included). ``distance_band`` [m] and ``min_height`` [m] come from
    RewardCfg (gripper_distance_band, gripper_min_height).
    """
    lim = panda.limits(tr.q.device, tr.q.dtype, cfg.model if model is None else model)
    qd, qdd, jerk = _rates(tr.q, dt, 3)  # (E, T - n, 14)
    vel, acc = _rates(tr.tcp_w, dt, 2)  # (E, T - n, 2, 3)
    worst = limit_use(tr.q, qd, qdd, jerk, vel, acc, lim)
    ratios = {f"{k}_ratio": worst[k].ratio for k in LIMIT_KINDS[1:]}
    excess = -worst["q"].margin  # (E,) [rad]
    limits_ok = excess <= 1e-9
    for v in ratios.values():
        limits_ok = limits_ok & (v <= 1.0)
    dist = (tr.tcp_w[:, :, 1] - tr.tcp_w[:, :, 0]).norm(dim=-1)  # (E, T) [m]
    max_pos, max_rot = tr.pos_residual.amax(1), tr.rot_residual.amax(1)
    return Feasibility(
        q_excess=excess,
        **ratios,
        max_pos_residual=max_pos,
        max_rot_residual=max_rot,
        distance_ok=((dist >= distance_band[0]) & (dist <= distance_band[1])).all(1),
        height_ok=(tr.tcp_w[..., 2] >= min_height).flatten(1).all(1),
        limits_ok=limits_ok,
        residual_ok=(max_pos <= cfg.max_pos_residual) & (max_rot <= cfg.max_rot_residual),
        worst=worst,
    )


def joint_limits(
    q: torch.Tensor, lim: panda.Limits, dt: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(E,) q excess [rad], qd and qdd ratios of q (E, T, 14) at the control rate dt [s]: the numbers
    ``feasibility`` reports for them (the same ops), without the jerk, Cartesian and residual checks,
    which need the FK. For the time-scaling passes, which decide on these three alone."""
    qd, qdd = _rates(q, dt, 2)
    return -position_use(q, lim).margin, rate_use(qd, lim.qd_max).ratio, rate_use(qdd, lim.qdd_max).ratio


def _rates(x: torch.Tensor, dt: float, order: int) -> list[torch.Tensor]:
    """Backward differences of x (E, T, ...) along time of orders 1..order over dt^n: (E, T - n, ...) each.
    Each order differences the one before, as ``torch.diff(x, n)`` does internally: the same bits."""
    out, d = [], x
    for n in range(1, order + 1):
        d = torch.diff(d, dim=1)
        out.append(d / dt**n)
    return out

"""Terminal rewards of the paper (Eq. 12-16) and the safety penalty, as pure functions -> (E,).

All terms are evaluated once, on the final state of a placement episode (sparse reward, Section IV-G).
Corner order is the cloth backend's (``sim.base``): 0, 1 grasped (row 0), 2, 3 free (last row).
Positions are world frame [m]; x points away from the robots (the fling direction).

Table I of the paper lists r_height = 7.69, which a raw Eq. 13 term (<= 1 for h >= 0) cannot reach at
weight 1, so the table's scale is not stated; we implement Eq. 12-16 as written and log raw and weighted
terms separately.
"""

from __future__ import annotations

import torch

from clothfling.config import RewardCfg

__all__ = [
    "TERMS",
    "mean_particle_height",
    "penalty",
    "safety_violation",
    "terminal_terms",
    "total",
    "weighted",
]

TERMS: tuple[str, ...] = ("area", "height", "corner_x", "direction")
"""Keys of ``terminal_terms`` and their weights ``RewardCfg.w_<key>``."""

_PAIRS = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))


def _check_batch(name: str, t: torch.Tensor, tail: tuple[int, ...]) -> None:
    """Clear error when a tensor does not have shape (E, *tail)."""
    if t.ndim != 1 + len(tail) or tuple(t.shape[1:]) != tail:
        want = ", ".join(["E", *map(str, tail)])
        raise ValueError(f"{name} must have shape ({want}); got {tuple(t.shape)}")


def terminal_terms(
    corners: torch.Tensor, mean_height: torch.Tensor, x_origin: float
) -> dict[str, torch.Tensor]:
    """Raw terms (E,) of Eq. 12-15 from the final corners (E, 4, 3) [m] world and mean height (E,) [m].

    area = sum_{i<j} |a_i - a_j| (Eq. 12); height = 1 / (1 + h) (Eq. 13);
    corner_x = 1/2 sum_{free} (a_x - x_origin) (Eq. 14);
    direction = 1/2 sum_{free} (a_x - x_origin) - 1/2 sum_{grasped} (a_x - x_origin) (Eq. 15).
    """
    _check_batch("corners", corners, (4, 3))
    _check_batch("mean_height", mean_height, ())
    if mean_height.shape[0] != corners.shape[0]:
        raise ValueError(f"mean_height has {mean_height.shape[0]} envs, corners {corners.shape[0]}")
    i = torch.tensor([p[0] for p in _PAIRS], device=corners.device)
    j = torch.tensor([p[1] for p in _PAIRS], device=corners.device)
    area = torch.linalg.vector_norm(corners[:, i] - corners[:, j], dim=-1).sum(dim=1)  # (E,) [m]
    dx = corners[..., 0] - float(x_origin)  # (E, 4) [m] x beyond the robot base
    free = 0.5 * (dx[:, 2] + dx[:, 3])  # (E,) [m]
    grasped = 0.5 * (dx[:, 0] + dx[:, 1])  # (E,) [m]
    return {
        "area": area,
        "height": 1.0 / (1.0 + mean_height.to(corners.dtype)),
        "corner_x": free,
        "direction": free - grasped,
    }


def weighted(terms: dict[str, torch.Tensor], cfg: RewardCfg) -> dict[str, torch.Tensor]:
    """Each raw term (E,) times its Eq. 16 weight ``cfg.w_<key>``; same keys."""
    missing = set(TERMS) - set(terms)
    if missing:
        raise KeyError(f"reward terms missing {sorted(missing)}; expected keys {TERMS}")
    return {k: getattr(cfg, f"w_{k}") * terms[k] for k in TERMS}


def total(terms: dict[str, torch.Tensor], cfg: RewardCfg) -> torch.Tensor:
    """(E,) r_T = gamma_a r_area + gamma_h r_height + gamma_x r_corner-x + gamma_d r_direction (Eq. 16)."""
    w = weighted(terms, cfg)
    return torch.stack([w[k] for k in TERMS], dim=0).sum(dim=0)


def safety_violation(tcp_w: torch.Tensor, cfg: RewardCfg) -> torch.Tensor:
    """(E,) bool: at any control step the TCP distance left its band or a TCP went below the min height.

    tcp_w (E, T, 2, 3) [m] world TCP positions of both arms at every control step. The band is
    inclusive: a distance exactly on a bound is allowed.
    """
    _check_batch("tcp_w", tcp_w, (tcp_w.shape[1] if tcp_w.ndim == 4 else -1, 2, 3))
    lo, hi = cfg.gripper_distance_band
    dist = torch.linalg.vector_norm(tcp_w[:, :, 0] - tcp_w[:, :, 1], dim=-1)  # (E, T) [m]
    bad_dist = (dist < lo) | (dist > hi) | ~torch.isfinite(dist)  # (E, T)
    bad_height = (tcp_w[..., 2] < cfg.gripper_min_height).any(dim=2)  # (E, T)
    return (bad_dist | bad_height).any(dim=1)


def penalty(violation: torch.Tensor, cfg: RewardCfg) -> torch.Tensor:
    """(E,) reward offset: -cfg.safety_penalty where ``violation`` (E,) bool is set, else 0."""
    _check_batch("violation", violation, ())
    return torch.where(violation, -cfg.safety_penalty, 0.0).to(torch.get_default_dtype())


def mean_particle_height(positions: torch.Tensor, active: torch.Tensor) -> torch.Tensor:
    """(E,) [m] mean z of the real particles, for Eq. 13; padding slots (``active`` False) are ignored.

    positions (E, N, 3) [m] world; active (E, N) bool (the backend's ``active_mask()``).
    """
    _check_batch("positions", positions, (positions.shape[1] if positions.ndim == 3 else -1, 3))
    if active.shape != positions.shape[:2]:
        raise ValueError(f"active must be (E, N) = {tuple(positions.shape[:2])}; got {tuple(active.shape)}")
    w = active.to(positions.dtype)  # (E, N)
    return (positions[..., 2] * w).sum(dim=1) / w.sum(dim=1).clamp_min(1.0)

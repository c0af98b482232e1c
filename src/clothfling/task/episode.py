"""What one FlingEnv episode hands back: its results, its recorded frames, and the motion diagnostics.

Apart from ``task.env`` so that evaluation, figures and tests can read an episode (and compute the
fling flag or peak speed of any corner or TCP path) without the env's stepping code. ``task.env``
imports the four it uses, so ``from clothfling.task.env import EpisodeResult`` keeps working.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch

from clothfling.robot.feasibility import Feasibility

FLING_AHEAD = 0.2
"""[m] The fling flag needs both free corners this far ahead (+x) of both grasped corners (issue 15)."""
FLING_HEIGHT = 0.2
"""[m] ... and both free corners higher than this, before any free corner reaches the ground band."""


@dataclass
class Recording:
    """Frames of the last episode, kept when ``FlingEnv.record_every > 0`` (for videos and figures)."""

    t: torch.Tensor  # (F,) [s] time of each kept frame from the episode start
    positions_w: torch.Tensor  # (F, E, N, 3) [m] world, padding collapsed
    q: torch.Tensor  # (F, E, 14) [rad] joint targets, arm 1 then arm 2
    tcp_w: torch.Tensor  # (F, E, 2, 3) [m] world


@dataclass
class EpisodeResult:
    """Per-env outcome of the last episode, for evaluation and plots (all (E,) unless noted)."""

    terms: dict[str, torch.Tensor]  # raw reward terms
    weighted: dict[str, torch.Tensor]  # weighted reward terms
    total: torch.Tensor  # reward given to PPO
    safety: torch.Tensor  # bool: gripper band or height broken
    diverged: torch.Tensor  # bool
    coverage_height_aware: torch.Tensor
    coverage_projected: torch.Tensor
    flipped: torch.Tensor
    overlap: torch.Tensor
    abs_xz: torch.Tensor  # (E, J+1, 2) [m] executed absolute trajectory (time-scaled where needed)
    final_positions: torch.Tensor  # (E, N, 3) [m] world, padding collapsed
    mesh_area_ratio: torch.Tensor  # 3-D area of the final mesh / (W x L): what coverage may reach
    tcp_w: torch.Tensor  # (E, J+1, 2, 3) [m] world TCPs as tracked, held after each env's motion
    corners_path_w: torch.Tensor  # (E, F, 4, 3) [m] world corners per frame (terminal ones after end_frame)
    last_frame: torch.Tensor  # int64: last motion frame (release follows; J where not time-scaled)
    end_frame: torch.Tensor  # int64: frame of the terminal state (last_frame + settle frames)
    peak_tcp_speed: torch.Tensor  # [m/s] fastest TCP, by finite differences of tcp_w at the control rate
    fling: torch.Tensor  # bool: the free corners flew ahead and high before touching down (fling_flag)
    fling_margin: torch.Tensor  # [m] how near the flag came (fling_measures; >= 0 where it is set)
    time_scale: torch.Tensor  # executed / requested placement duration (1 = run as commanded)
    rejected: torch.Tensor  # bool: needed more than env.max_time_scale, so the arms stood still
    requested: Feasibility  # limit ratios of the placement as the policy commanded it
    executed: Feasibility  # limit ratios of what ran (equal to requested where not time-scaled)

    def of_env(self, i: int) -> dict[str, torch.Tensor]:
        """Env ``i``'s fields by dotted name (``terms.area``, ``executed.worst.qd.ratio``, ...), the paths
        cut to its own frames: a batch pads them to its longest env, and what env i ran must not
        depend on that (tests/task/test_batch_invariance.py)."""
        n_motion, n_end = int(self.last_frame[i]) + 1, int(self.end_frame[i]) + 1
        own = {"abs_xz": n_motion, "tcp_w": n_motion, "corners_path_w": n_end}
        out = _flat_row(self, i, "")
        return {k: v[: own[k]] if k in own else v for k, v in out.items()}


def _flat_row(x, i: int, prefix: str) -> dict[str, torch.Tensor]:
    """Row ``i`` of every tensor in the nest of dataclasses and dicts ``x``, by dotted name."""
    if isinstance(x, torch.Tensor):
        return {prefix[:-1]: x[i]}
    items = (
        x.items() if isinstance(x, dict) else ((f.name, getattr(x, f.name)) for f in dataclasses.fields(x))
    )
    out: dict[str, torch.Tensor] = {}
    for k, v in items:
        out |= _flat_row(v, i, f"{prefix}{k}.")
    return out


def peak_speed(tcp_w: torch.Tensor, dt: float) -> torch.Tensor:
    """(E,) [m/s] fastest TCP of either arm: backward differences of tcp_w (E, T, 2, 3) [m] over dt [s]."""
    if tcp_w.shape[1] < 2:
        return tcp_w.new_zeros(tcp_w.shape[0])
    return (torch.linalg.vector_norm(torch.diff(tcp_w, dim=1), dim=-1) / dt).flatten(1).amax(1)


def _fling_gaps(
    corners_path_w: torch.Tensor, end_frame: torch.Tensor, ground_band: float, ahead: float, height: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per frame (E, F): counted (before end_frame and before any free corner entered the ground band),
    how far [m] the free corners' rearmost x is past the grasped corners' foremost x + ``ahead``, and
    how far their lowest z is above ``height``."""
    f = torch.arange(corners_path_w.shape[1], device=corners_path_w.device)  # (F,)
    valid = f.unsqueeze(0) <= end_frame.unsqueeze(1)  # (E, F)
    free, grasped = corners_path_w[:, :, 2:], corners_path_w[:, :, :2]  # (E, F, 2, 3)
    landed = (free[..., 2] <= ground_band).any(-1) & valid  # (E, F)
    airborne = torch.cumsum(landed.int(), 1) == 0  # (E, F) no free corner in the band up to here
    ahead_gap = free[..., 0].amin(-1) - (grasped[..., 0].amax(-1) + ahead)  # (E, F) [m]
    high_gap = free[..., 2].amin(-1) - height  # (E, F) [m]
    return valid & airborne, ahead_gap, high_gap


def fling_flag(
    corners_path_w: torch.Tensor,
    end_frame: torch.Tensor,
    ground_band: float,
    ahead: float = FLING_AHEAD,
    height: float = FLING_HEIGHT,
) -> torch.Tensor:
    """(E,) bool: at some frame before any free corner has entered the ground band, both free corners
    are >= ``ahead`` [m] in x beyond both grasped corners and higher than ``height`` [m].

    corners_path_w (E, F, 4, 3) [m] world in the rewards' order (0, 1 grasped, 2, 3 free); frames after
    end_frame (E,) do not count. A lay-down keeps its free edge behind or below that, so it never sets it.
    """
    return fling_measures(corners_path_w, end_frame, ground_band, ahead, height)[0]


def fling_measures(
    corners_path_w: torch.Tensor,
    end_frame: torch.Tensor,
    ground_band: float,
    ahead: float = FLING_AHEAD,
    height: float = FLING_HEIGHT,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(E,) ``fling_flag`` and (E,) fling margin [m] from one pass over the corner path. The margin says
    how near an episode came to the flag: the best counted frame's smaller gap of ``_fling_gaps``
    (>= 0 where the flag is set, up to its strict height test; -inf with no counted frame). A
    diagnostic and a search objective: the flag alone says nothing about a near miss."""
    counted, ahead_gap, high_gap = _fling_gaps(corners_path_w, end_frame, ground_band, ahead, height)
    flag = (counted & (ahead_gap >= 0) & (high_gap > 0)).any(1)
    gap = torch.minimum(ahead_gap, high_gap)  # (E, F)
    return flag, torch.where(counted, gap, torch.full_like(gap, -torch.inf)).amax(1)

"""Scripted scenes for ``clothfling bench``: the engine issue's swing scene and issue 6's motion suite.

Everything here is a pure function of time and returns batched gripper targets; the grasped corners
of env ``e`` sit at ``mid_w[e] -+ (0, W/2, 0)``. World frame: ground z = 0, the fling goes toward +x.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from clothfling.sim.base import ClothBackend

HANG_Z = 0.9
"""Height of the grasped edge at the start of every scene [m] (world)."""
PRE_SETTLE_S = 0.5
"""The swing scene's cloth hangs this long, untimed, before the swing: it is built straight, not at rest."""


def grasp_from_mid(mid_w: torch.Tensor, width: float) -> torch.Tensor:
    """(E, 2, 3) [m] grasped corners 0 (y = -W/2) and 1 (y = +W/2) around the edge midpoint (E, 3)."""
    off = torch.tensor([0.0, width / 2, 0.0], dtype=mid_w.dtype, device=mid_w.device)
    return torch.stack([mid_w - off, mid_w + off], dim=1)


def swing_mid(t: float, envs: int, amplitude: float = 0.15, hz: float = 1.0) -> torch.Tensor:
    """(E, 3) [m] edge midpoint of the swing scene: 1 Hz sine of ``amplitude`` in x and in z."""
    s = amplitude * math.sin(2.0 * math.pi * hz * t)
    return torch.tensor([s, 0.0, HANG_Z + s]).expand(envs, 3).clone()


def hang(cloth: ClothBackend, grasp_w: torch.Tensor, frame_dt: float) -> None:
    """Hold the cloth at ``grasp_w`` (E, 2, 3) for PRE_SETTLE_S, so the swing starts from rest."""
    for _ in range(round(PRE_SETTLE_S / frame_dt)):
        cloth.step(grasp_w)


def swing_schedule(envs: int, width: float, swing_s: float, after_s: float, frame_dt: float):
    """Frames of the swing scene after its hang: (k, grasp target (E, 2, 3) [m], open the grippers now).

    The grippers follow ``swing_mid`` for ``swing_s``, open on the first frame after it, and the targets
    then stay where the swing ended for ``after_s``.
    """
    n_swing = round(swing_s / frame_dt)
    for k in range(n_swing + round(after_s / frame_dt)):
        yield k, grasp_from_mid(swing_mid(min(k + 1, n_swing) * frame_dt, envs), width), k == n_swing


def edge_stretch(positions: torch.Tensor, rows: torch.Tensor, cols: int, lengths: torch.Tensor, width: float):
    """(E,) max structural edge length / rest length over each env's real edges (rest from W, L, grid)."""
    e, n_max, _ = positions.shape
    rows_max = n_max // cols
    x = positions.reshape(e, rows_max, cols, 3)
    dev = positions.device
    h = torch.linalg.norm(x[:, :, 1:] - x[:, :, :-1], dim=-1) / (width / (cols - 1))  # (E, R, C-1)
    dy = (lengths.to(dev) / (rows.to(dev) - 1)).view(e, 1, 1)
    v = torch.linalg.norm(x[:, 1:] - x[:, :-1], dim=-1) / dy  # (E, R-1, C)
    r = torch.arange(rows_max, device=dev).view(1, -1, 1)
    h = torch.where(r < rows.to(dev).view(e, 1, 1), h, 0.0)
    v = torch.where(r[:, 1:] < rows.to(dev).view(e, 1, 1), v, 0.0)
    return torch.nan_to_num(torch.maximum(h.amax((1, 2)), v.amax((1, 2))), nan=float("inf"))


def _min_jerk(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


def _waypoint_path(t: float, points: list[tuple[float, float]], times: list[float]) -> tuple[float, float]:
    """(x, z) [m] along min-jerk segments between ``points`` reached at cumulative ``times`` [s]."""
    t0 = 0.0
    for (x0, z0), (x1, z1), t1 in zip(points[:-1], points[1:], times, strict=True):
        if t <= t1:
            s = _min_jerk((t - t0) / (t1 - t0))
            return x0 + s * (x1 - x0), z0 + s * (z1 - z0)
        t0 = t1
    return points[-1]


@dataclass(frozen=True)
class Motion:
    """A fixed scripted gripper path in the x-z plane (the same for every cloth length)."""

    name: str
    points: tuple[tuple[float, float], ...]
    """(x, z) waypoints of the edge midpoint [m] (world)."""
    times: tuple[float, ...]
    """Cumulative arrival time at each waypoint after the first [s]."""
    release: bool
    """Open both grippers when the path ends."""

    @property
    def duration(self) -> float:
        return self.times[-1]

    def mid(self, t: float) -> tuple[float, float]:
        return _waypoint_path(t, list(self.points), list(self.times))

    def scaled(self, factor: float) -> Motion:
        """The same path executed ``factor`` times as long (a robot's timing error)."""
        return Motion(self.name, self.points, tuple(t * factor for t in self.times), self.release)


def motion_suite() -> list[Motion]:
    """Issue 6's suite: slow lay-down, fling at two speeds, each with and without release."""
    lay = ((0.0, HANG_Z), (-0.30, 0.45), (-0.70, 0.02))
    fling = ((0.0, HANG_Z), (0.25, 0.95), (-0.45, 0.02))
    base = [
        ("lay_down_slow", lay, (1.5, 3.0)),
        ("fling_slow", fling, (0.6, 1.5)),
        ("fling_fast", fling, (0.4, 0.9)),
    ]
    return [
        Motion(f"{name}_{'release' if rel else 'hold'}", pts, times, rel)
        for name, pts, times in base
        for rel in (True, False)
    ]


SUITE_LENGTHS = (0.45, 0.575, 0.70)
"""Cloth lengths of the motion suite [m]."""
TIME_SCALES = (0.96, 0.98, 1.0, 1.02, 1.04)
"""Ensemble of execution-time factors per motion: flings bifurcate (fold or not) under a 2 % timing
change, so backends are compared on ensemble means over these, not on one trajectory."""


def run_suite(cloth: ClothBackend, motions: list[Motion], width: float, settle_s: float, frame_dt: float):
    """Drive env ``m * L + l`` with motion ``m``; release where asked; hold still ``settle_s`` at the end."""
    per = cloth.num_envs // len(motions)
    total = max(m.duration for m in motions) + settle_s
    grasped = torch.ones(cloth.num_envs, 2, dtype=torch.bool)
    for k in range(round(total / frame_dt)):
        t = (k + 1) * frame_dt
        xz = torch.tensor([m.mid(t) for m in motions]).repeat_interleave(per, 0)  # (E, 2)
        mid = torch.stack([xz[:, 0], torch.zeros(cloth.num_envs), xz[:, 1]], 1)  # (E, 3)
        released = torch.tensor([m.release and t > m.duration for m in motions]).repeat_interleave(per)
        if bool((released & grasped[:, 0]).any()):
            grasped &= ~released.unsqueeze(1)
            cloth.set_grasped(grasped.to(cloth.device))
        cloth.step(grasp_from_mid(mid, width).to(cloth.device))

"""What ``clothfling replay`` checks before anything reaches an arm: a file is refused, not trusted.

The stream is checked exactly as it will be sent: every ``speed``-th sample of the file (``stream_indices``,
the replay's own), 1 ms apart. Its joint position, velocity, acceleration and jerk, and its TCP speed and
acceleration, are finite differences of those commands (what the robot's own limit check computes from
them) measured by the export report's checker (``robot.limits.limit_use``, ``report.worst_json``,
``report.violations``: one implementation for both) against the chosen robot's table. Beyond the joint
limits: a NaN or inf; either TCP below the table plane plus ``TABLE_MARGIN`` or outside ``WORKSPACE``;
the two arms' links (capsules of radius ``LINK_RADIUS`` between consecutive joint origins, from the FK)
closer than ``ARM_GAP``; and, once connected but before any command, a first sample farther than
``MAX_START_GAP`` from an arm's present pose (the approach move is a straight joint-space line, safe
only over a short way). Each problem is one line naming arm, joint or link, sample and time.
"""

from __future__ import annotations

import numpy as np
import torch

from clothfling.robot import panda
from clothfling.robot.limits import LIMIT_KINDS, limit_use
from clothfling.robot.scene import Scene

DT = 1e-3
"""libfranka's control period [s]: one sample per cycle."""
TABLE_MARGIN = 0.02
"""[m] the lowest a TCP may go above the table plane (z = 0 world): the task's gripper_min_height."""
WORKSPACE = ((-0.5, 1.0), (-1.0, 1.0), (0.0, 1.3))
"""World box [m] (x, y, z) both TCPs must stay in: the bases at y = -+0.75 m, the work ahead of them (+x)."""
LINK_RADIUS = 0.08
"""[m] capsule radius of every Panda link (its collision model's spheres reach ~0.08 m)."""
ARM_GAP = 0.05
"""[m] least distance between the two arms' link capsules."""
MAX_START_GAP = 0.5
"""[rad] largest joint distance from an arm's present pose to the trajectory's first sample."""


def stream_indices(n: int, speed: float) -> np.ndarray:
    """Indices of the samples a replay at ``speed`` sends: every speed-th, and always the last."""
    idx = np.round(np.arange(0, n - 1 + 1e-9, speed)).astype(int)
    idx[-1] = n - 1
    return idx


def _where(sample: int) -> str:
    return f"sample {sample} (t = {sample * DT:.3f} s)"


def _finite(q: np.ndarray) -> list[str]:
    bad = np.argwhere(~np.isfinite(q))  # (B, 2) sample, column
    if not len(bad):
        return []
    s, c = (int(v) for v in bad[0])
    return [f"arm {c // 7 + 1} joint {c % 7 + 1} is {q[s, c]} at {_where(s)}: not a number"]


def _rates(x: torch.Tensor) -> list[torch.Tensor]:
    """First, second and third backward differences of x (T, ...) at 1 kHz, each (1, T - k, ...)."""
    out, d = [], x
    for _ in range(3):
        d = torch.diff(d, dim=0) / DT
        out.append(d[None])
    return out


def _limits(q: torch.Tensor, tcp: torch.Tensor, model: str) -> list[str]:
    """Lines for each limit of ``model`` the stream breaks (the export report's checker and wording)."""
    from clothfling.export.report import violations, worst_json

    qd, qdd, jerk = _rates(q)
    vel, acc, _ = _rates(tcp)
    use = limit_use(q[None], qd, qdd, jerk, vel, acc, panda.limits(model=model))
    t = (np.arange(len(q)) * DT).tolist()
    entry = {model: {k: worst_json(use[k], k, t) for k in LIMIT_KINDS}}
    lines = violations(entry, model, "stream")
    return [
        f"{line} [sample {round(entry[model][k]['t_s'] / DT)}]" for line, k in _broken(entry[model], lines)
    ]


def _broken(table: dict, lines: list[str]) -> list[tuple[str, str]]:
    kinds = [k for k in LIMIT_KINDS if not table[k]["ok"]]
    return list(zip(lines, kinds, strict=True))


def _tcp_place(tcp: np.ndarray) -> list[str]:
    """Lines for a TCP (T, 2, 3) [m] world below the table margin or outside the workspace box."""
    out = []
    for arm in range(2):
        z = tcp[:, arm, 2]
        low = np.flatnonzero(z < TABLE_MARGIN)
        if len(low):
            s = int(low[0])
            out.append(
                f"arm {arm + 1} TCP at z = {z[s]:.3f} m, under the table plane + {TABLE_MARGIN} m, "
                f"at {_where(s)}"
            )
        for axis, (lo, hi) in zip("xyz", WORKSPACE, strict=True):
            v = tcp[:, arm, "xyz".index(axis)]
            off = np.flatnonzero((v < lo) | (v > hi))
            if len(off):
                s = int(off[0])
                out.append(
                    f"arm {arm + 1} TCP {axis} = {v[s]:.3f} m outside the workspace [{lo}, {hi}], "
                    f"at {_where(s)}"
                )
    return out


def _segment_distance(p0, p1, q0, q1) -> torch.Tensor:
    """Least distance between segments p0-p1 and q0-q1 (..., 3) (Ericson's closest points, clamped)."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e = (d1 * d1).sum(-1), (d2 * d2).sum(-1)
    b, c, f = (d1 * d2).sum(-1), (d1 * r).sum(-1), (d2 * r).sum(-1)
    denom = (a * e - b * b).clamp_min(1e-12)
    s = ((b * f - c * e) / denom).clamp(0, 1)
    t = ((b * s + f) / e.clamp_min(1e-12)).clamp(0, 1)
    s = ((b * t - c) / a.clamp_min(1e-12)).clamp(0, 1)
    return ((p0 + d1 * s[..., None]) - (q0 + d2 * t[..., None])).norm(dim=-1)


def link_points(q: torch.Tensor, scene: Scene) -> torch.Tensor:
    """(T, 2, 9, 3) [m] world: each arm's base origin, its 7 joint origins and its TCP."""
    q2 = q.reshape(len(q), 2, 7)
    joints, tcp = panda.frames(q2, base=scene.base_w.to(q.dtype), tool=scene.tool.to(q.dtype))
    base = scene.base_w[:, :3, 3].to(q.dtype).expand(len(q), 2, 3)
    return torch.cat([base[:, :, None], joints[..., :3, 3], tcp[..., None, :3, 3]], dim=2)


def _arm_gap(points: torch.Tensor) -> list[str]:
    """A line if the two arms' link capsules come closer than ARM_GAP (points (T, 2, 9, 3))."""
    a0, a1 = points[:, 0, :-1, None], points[:, 0, 1:, None]  # (T, 8, 1, 3) arm 1's links
    b0, b1 = points[:, 1, None, :-1], points[:, 1, None, 1:]  # (T, 1, 8, 3) arm 2's links
    gap = _segment_distance(a0, a1, b0, b1) - 2 * LINK_RADIUS  # (T, 8, 8)
    flat = gap.flatten(1).min(1)
    s = int(flat.values.argmin())
    if float(flat.values[s]) >= ARM_GAP:
        return []
    i, j = divmod(int(flat.indices[s]), 8)
    return [
        f"arm 1 link {i + 1} and arm 2 link {j + 1} come {float(flat.values[s]) * 1000:.0f} mm apart "
        f"(capsules of {LINK_RADIUS} m; least {ARM_GAP} m) at {_where(s)}"
    ]


def check_stream(
    q: np.ndarray, speed: float, model: str, scene: Scene, limit_test: bool = False
) -> list[str]:
    """Every reason to refuse the stream of ``q`` (T, 14) [rad] at ``speed`` for ``model``; [] if none.

    ``limit_test`` leaves out the joint and TCP rate limits (the robot's own refusal is then under test);
    NaN, table, workspace and arm-to-arm are checked whatever it says.
    """
    bad = _finite(q)
    if bad:
        return bad
    cmd = torch.from_numpy(
        np.ascontiguousarray(q[stream_indices(len(q), speed)], dtype=np.float64)
    )  # (N, 14)
    points = link_points(cmd, scene)  # (N, 2, 9, 3)
    tcp = points[:, :, -1]  # (N, 2, 3)
    out = [] if limit_test else _limits(cmd, tcp, model)
    return out + _tcp_place(tcp.numpy()) + _arm_gap(points)


def check_start(q0: np.ndarray, present: np.ndarray, arm: int) -> str | None:
    """A line if the first sample q0 (7,) is more than MAX_START_GAP from the arm's present pose (7,)."""
    gap = np.abs(np.asarray(q0) - np.asarray(present))
    j = int(gap.argmax())
    if gap[j] <= MAX_START_GAP:
        return None
    return (
        f"arm {arm} joint {j + 1} is {gap[j]:.3f} rad from the trajectory's first sample "
        f"(sample 0, t = 0.000 s); the approach allows {MAX_START_GAP} rad: move the arm near the start first"
    )


__all__ = ["check_start", "check_stream", "link_points", "stream_indices"]

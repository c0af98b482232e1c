"""Time-scaling placements into the robot's joint limits (issue 15 item 3; ``RobotCfg.model``: Panda or FR3).

The robot layer's own business: it needs the two arms (``Arms``: their IK start, scene and the rules a
placement is checked by), not the env that owns them.

Why time-scaling and not rejection: measured on main 533d9e2 (``EnvCfg()`` defaults, 120 Hz), the zero
action breaks the joint-velocity limit 2.9x and the acceleration limit 7.6x, and so do 512 of 512 random
actions at PPO's initial std 0.5 and 1.0 (median 2.9x / 8.4x, worst 7.2x / 49x): a penalty for every
infeasible placement would give PPO one reward for every action it can start from.

How: a placement is a path p(sigma) sampled at the control rate, sigma the DMP's own time. Each control
segment gets a slow-down factor s >= 1 from the joint velocity and acceleration it needs (qd scales as
1/s, qdd as 1/s^2 for the same joint path), widened by a max filter and smoothed so that the warp's own
acceleration term (dq/dsigma * d^2 sigma / dt^2) stays small, and the path is re-sampled at the control
rate in the warped time by cubic Hermite interpolation of the DMP's positions and velocities. Only the
fast segments are slowed: the geometric path is unchanged, holds stay holds, and a placement already
within the limits is not touched at all. The warped path's joint path is the base tracking's re-timed
along the same warp (``warp_joints``: the IK of the same geometric path at other times; ``retrack=True``
re-runs the IK instead, ~2x the time-scaling cost for 0.1-0.2 mm lower residuals, tests/robot/test_retime.py),
and checked with ``robot.feasibility``; where it still fails, the factors are raised where the path
needs it (``local_refine``) and, in the last pass, uniformly by the excess the check reports.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from clothfling.config import RobotCfg
from clothfling.robot import panda
from clothfling.robot.dual_arm import Tracking, residuals, track
from clothfling.robot.feasibility import Feasibility, feasibility, joint_limits
from clothfling.robot.scene import Scene

__all__ = [
    "HOLD_FRAMES",
    "Arms",
    "TARGET_RATIO",
    "Scaled",
    "hold",
    "local_refine",
    "refine_factors",
    "reject_slow",
    "segment_factors",
    "smooth_factors",
    "time_scale",
    "untouched",
    "warp_joints",
    "warp_path",
    "within_limits",
]

TARGET_RATIO = 0.95
"""Aim the velocity and acceleration ratios this far below 1: the re-tracked IK path scales as 1/s only
to first order, so the check after the warp needs a little room."""
SMOOTH_S = 0.1
"""Width of the average filter on the factors [s] (the max filter reaches this far either side). Measured
on 256 + 256 random actions (std 0.5 and 1.0): 0.1 s brings all 512 within the limits in <= 4 passes,
median motion 4.4 / 4.6 s (3.0 s requested), 90th percentile 5.1 / 5.6 s, longest 5.8 / 7.7 s; 0.05 s
leaves 8 of 512 beyond them after 4 passes."""
PASSES = 4
"""Warp-and-check passes at most (the last after a uniform raise by the excess the check reports)."""
HOLD_FRAMES = 2
"""Frames of hold checked after the motion's end: the arms stop there (the env holds q during settle)."""


def within_limits(f: Feasibility) -> torch.Tensor:
    """(E,) bool: joint position, velocity and acceleration at the control rate within the model's limits.

    These are the limits the issue enforces; jerk and the Cartesian ratios are reported, not enforced.
    """
    return _within(f.q_excess, f.qd_ratio, f.qdd_ratio)


def _within(q_excess: torch.Tensor, qd_ratio: torch.Tensor, qdd_ratio: torch.Tensor) -> torch.Tensor:
    """(E,) bool ``within_limits`` from the three numbers it reads ((E,) each)."""
    return (q_excess <= 1e-9) & (qd_ratio <= 1.0) & (qdd_ratio <= 1.0)


def segment_factors(q: torch.Tensor, dt: float, qd_max: torch.Tensor, qdd_max: torch.Tensor) -> torch.Tensor:
    """(E, T) slow-down factor >= 1 per control segment of the joint path q (E, T+1, D) [rad].

    Segment k (frames k -> k+1) needs s >= |dq| / dt / qd_max and s >= sqrt(|d2q| / dt^2 / qdd_max) at
    its two end frames (qd_max, qdd_max (D,)), both over ``TARGET_RATIO``.
    """
    rv = ((q[:, 1:] - q[:, :-1]).abs() / dt / qd_max).amax(-1)  # (E, T)
    ra = (torch.diff(q, n=2, dim=1).abs() / dt**2 / qdd_max).amax(-1)  # (E, T-1) at frames 1..T-1
    ra = F.pad(ra, (1, 1))  # (E, T+1) frames 0..T (no second difference at the ends)
    ra = torch.maximum(ra[:, :-1], ra[:, 1:])  # (E, T) worse end of each segment
    return torch.maximum(rv / TARGET_RATIO, (ra / TARGET_RATIO).sqrt()).clamp_min(1.0)


def smooth_factors(s: torch.Tensor, width: int) -> torch.Tensor:
    """(E, T) factors widened by a centred max filter of 2 ``width`` - 1 segments, then averaged over
    ``width``.

    Each max window reaches ``width`` - 1 segments either side, so every value the average at k takes in
    has seen s[k]: the result is >= s everywhere. The average bounds how fast the warp rate changes
    (by (max s - 1) / width per segment), i.e. its acceleration term.
    """
    if width <= 1:
        return s
    x = s.unsqueeze(1)  # (E, 1, T)
    x = F.max_pool1d(F.pad(x, (width - 1, width - 1), mode="replicate"), 2 * width - 1, stride=1)
    left, right = (width - 1) // 2, width // 2
    x = F.avg_pool1d(F.pad(x, (left, right), mode="replicate"), width, stride=1)
    return x.squeeze(1).clamp_min(1.0)


def local_refine(s: torch.Tensor, s_warped: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
    """(E, T) factors s times the worst factor s_warped (E, J) still needed on each warped segment j,
    mapped back to the original segment k[:, j] it samples (k (E, J+1) from ``warp_path``)."""
    need = torch.ones_like(s).scatter_reduce(1, k[:, :-1], s_warped.to(s.dtype), reduce="amax")  # (E, T)
    return s * need


def refine_factors(s: torch.Tensor, qd_ratio: torch.Tensor, qdd_ratio: torch.Tensor) -> torch.Tensor:
    """(E, T) factors s raised uniformly by the excess a check still found ((E,) ratios)."""
    excess = torch.maximum(qd_ratio, qdd_ratio.clamp_min(0.0).sqrt()) / TARGET_RATIO  # (E,)
    return s * excess.clamp_min(1.0).to(s.dtype).unsqueeze(1)


def warp_path(
    xz: torch.Tensor, vel: torch.Tensor, s: torch.Tensor, dt: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Re-sample the path xz (E, T+1, 2) [m] with velocities vel (E, T+1, 2) [m/s] in warped time.

    Segment k lasts s[:, k] * dt (s (E, T) >= 1). Returns the path at the control rate (E, J+1, 2) [m],
    J the longest env's frames, each env holding its end point after its own last frame n (E,) int64,
    and the source segment of every output frame k (E, J+1). Cubic Hermite: C1 and exact at the knots.
    """
    k, u, n = _warp_index(s, dt, xz.shape[1])
    return _hermite(*_path_knots(xz, vel, dt), k, u).to(xz.dtype), n, k


def _path_knots(xz: torch.Tensor, vel: torch.Tensor, dt: float) -> tuple[torch.Tensor, torch.Tensor]:
    """``warp_path``'s knots xz (E, T+1, 2) in float64 and their slopes [m per source frame]."""
    return xz.double(), vel.double() * dt


def _warp_index(s: torch.Tensor, dt: float, t1: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Source segment k (E, J+1), its fraction u (E, J+1, 1) and last frame n (E,) of each warped frame."""
    e = s.shape[0]
    d = s.to(torch.float64) * dt  # (E, T) [s] warped segment durations
    c = F.pad(torch.cumsum(d, 1), (1, 0)).contiguous()  # (E, T+1) [s] warped time of each knot
    n = torch.ceil(c[:, -1] / dt - 1e-6).long()  # (E,) last frame of each env
    t = torch.arange(int(n.max()) + 1, dtype=torch.float64, device=s.device) * dt  # (J+1,) [s]
    t = t.expand(e, -1).contiguous()  # (E, J+1)
    k = (torch.searchsorted(c, t, right=True) - 1).clamp(0, t1 - 2)  # (E, J+1) segment index
    u = ((t - c.gather(1, k)) / d.gather(1, k)).clamp(0.0, 1.0).unsqueeze(-1)  # (E, J+1, 1)
    return k, u, n


def _hermite(p: torch.Tensor, m: torch.Tensor, k: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Cubic Hermite of knots p (E, T+1, D) with slopes m (E, T+1, D) per segment at (k, u) -> (E, J+1, D).

    The knots are rows of the flattened (E (T+1), D) arrays (one ``index_select`` each) and the sum is
    accumulated in place, left to right: the values of the plain gathers and sum, at a third of the cost.
    """
    e, t1, d = p.shape
    row = (k + t1 * torch.arange(e, device=k.device).unsqueeze(1)).reshape(-1)  # (E (J+1),)
    pf, mf = p.reshape(e * t1, d), m.reshape(e * t1, d)
    p0, p1 = (pf.index_select(0, r).view(e, -1, d) for r in (row, row + 1))  # (E, J+1, D)
    m0, m1 = (mf.index_select(0, r).view(e, -1, d) for r in (row, row + 1))
    u2, u3 = u * u, u * u * u
    out = (2 * u3 - 3 * u2 + 1) * p0
    out += (u3 - 2 * u2 + u) * m0
    out += (3 * u2 - 2 * u3) * p1
    out += (u3 - u2) * m1
    return out


def warp_joints(q: torch.Tensor, s: torch.Tensor, dt: float) -> torch.Tensor:
    """The joint path q (E, T+1, D) [rad] re-timed like ``warp_path`` re-times its positions -> (E, J+1, D).

    The warped path is the same geometric path, so its IK is the same joint path at the warped times:
    cubic Hermite with central-difference slopes (one-sided at the ends), exact at the knots, C1.
    """
    k, u, _ = _warp_index(s, dt, q.shape[1])
    return _hermite(*_joint_knots(q), k, u).to(q.dtype)


def _joint_knots(q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``warp_joints``' knots q (E, T+1, D) in float64 and their slopes [rad per source frame]."""
    qd = q.double()
    m = torch.empty_like(qd)  # (E, T+1, D)
    m[:, 1:-1] = (qd[:, 2:] - qd[:, :-2]) / 2
    m[:, 0], m[:, -1] = qd[:, 1] - qd[:, 0], qd[:, -1] - qd[:, -2]
    return qd, m


def _retimed(q: torch.Tensor, wx: torch.Tensor, base: Tracking) -> Tracking:
    """Tracking of the warped path wx (E', J+1, 2) by the re-timed base joint path q (E', J+1, 14), with
    its exact residuals against wx (no IK re-run: a re-track costs an IK pass per frame)."""
    tcp_w, e_pos, e_rot = residuals(q, wx.to(q.dtype), base.scene)
    return Tracking(q, tcp_w.to(base.tcp_w.dtype), e_pos, e_rot, base.scene)


def hold(x: torch.Tensor, frames: int) -> torch.Tensor:
    """x (E, T, ...) extended to (E, frames, ...) by repeating its last frame (the arms stand still)."""
    extra = frames - x.shape[1]
    return x if extra <= 0 else torch.cat([x, x[:, -1:].expand(-1, extra, *x.shape[2:])], 1)


def _held(tr: Tracking, frames: int) -> Tracking:
    """A tracking result held at its last frame up to ``frames`` frames."""
    held = (hold(x, frames) for x in (tr.q, tr.tcp_w, tr.pos_residual, tr.rot_residual))
    return Tracking(*held, scene=tr.scene)


@dataclass
class Scaled:
    """A placement as executed after ``time_scale`` (all (E,) unless noted)."""

    xz: torch.Tensor  # (E, J+1, 2) [m] world absolute path at the control rate, held after ``last``
    tracking: Tracking  # (E, J+1, ...) its dual-arm IK (q, TCPs, residuals)
    last: torch.Tensor  # int64 last motion frame of each env (T where untouched)
    time_scale: torch.Tensor  # executed / requested motion duration (1 where untouched)
    requested: Feasibility  # check of the requested placement
    executed: Feasibility  # check of what runs
    rejected: torch.Tensor  # bool: slowed past ``max_scale``, so the arms stood still


@dataclass(frozen=True)
class Arms:
    """The two arms a placement runs on: where their IK starts and the rules it is checked by.

    An explicit record, so that retiming calls the robot layer's ``track`` and ``feasibility`` itself
    instead of being handed an env's methods."""

    robot: RobotCfg
    scene: Scene
    q0: torch.Tensor  # (E, 14) [rad] start posture of each env, arm 1 then arm 2
    distance_band: tuple[float, float]  # [m] safe gripper distance (the safety penalty's band)
    min_height: float  # [m] lowest safe gripper height
    dt: float  # [s] control period

    def track(self, xz: torch.Tensor, envs: torch.Tensor | None = None) -> Tracking:
        """Dual-arm IK of paths xz (E', T, 2) [m] of ``envs`` (E',) (default all) from their start
        postures; TCPs as float32, the cloth's precision."""
        tr = track(xz, self.robot, self.q0 if envs is None else self.q0[envs], self.scene)
        tr.tcp_w = tr.tcp_w.to(torch.float32)
        return tr

    def check(self, tr: Tracking) -> Feasibility:
        """``robot.feasibility`` of a tracking with these arms' safety rules and control rate."""
        return feasibility(tr, self.robot, self.distance_band, self.min_height, dt=self.dt)


def untouched(xz: torch.Tensor, arms: Arms) -> Scaled:
    """The placement xz (E, T+1, 2) [m] as requested, tracked and checked (env.limits = "off")."""
    e, t1, _ = xz.shape
    tr = _held(arms.track(xz, torch.arange(e, device=xz.device)), t1 + HOLD_FRAMES)
    f = arms.check(tr)
    last = torch.full((e,), t1 - 1, dtype=torch.long, device=xz.device)
    ones = torch.ones(e, dtype=torch.float64, device=xz.device)
    rejected = torch.zeros(e, dtype=torch.bool, device=xz.device)
    return Scaled(hold(xz, t1 + HOLD_FRAMES), tr, last, ones, f, f, rejected)


def time_scale(
    xz: torch.Tensor,
    vel: torch.Tensor,
    arms: Arms,
    retrack: bool = False,
    max_scale: float = 0.0,
    velocity_only: bool = False,
    speedup: float = 1.0,
) -> Scaled:
    """Slow the infeasible placements xz (E, T+1, 2) [m] (velocities vel, [m/s]) down into the limits.

    ``arms.track(path (E', J+1, 2), env_index (E',))`` runs the dual-arm IK of those envs at the control
    period ``arms.dt``; the tables of ``arms.robot.model`` (``panda.limits``) are what the factors start
    from and each pass checks q, qd and qdd against (``joint_limits``: ``arms.check``'s numbers for them
    without the FK); the check of what runs is ``arms.check``'s. Placements within the limits keep
    their exact tracking. The warped paths get the base joint path re-timed (``warp_joints``, with its
    exact residuals in the last pass) unless ``retrack`` or the base tracking has no scene: then the IK
    is re-run on every warped path (~4x the IK time).

    ``max_scale`` > 0 rejects every placement that would run more than that many times as long as
    commanded (``reject_slow``); the ones whose first factors already say so are not warped at all.
    ``velocity_only`` (``env.limits = "velocity"``) slows down for joint position and velocity alone;
    ``speedup`` >= 1 lets placements run that many times as fast as the limits allow (velocity limits
    x speedup, acceleration x speedup^2: ``env.limits_speedup``, a training curriculum's relaxation).
    """
    base, dt = untouched(xz, arms), arms.dt
    req = base.requested
    qdd = torch.zeros_like(req.qdd_ratio) if velocity_only else req.qdd_ratio / speedup**2
    todo = ~_within(req.q_excess, req.qd_ratio / speedup, qdd)  # (E,)
    if not bool(todo.any()):
        return base
    t1, joints = xz.shape[1], base.tracking.q
    idx = todo.nonzero().squeeze(1)  # (E',)
    tables = panda.limits(xz.device, joints.dtype, arms.robot.model)
    qdd_max = torch.full_like(tables.qdd_max, torch.inf) if velocity_only else tables.qdd_max * speedup**2
    tables = dataclasses.replace(tables, qd_max=tables.qd_max * speedup, qdd_max=qdd_max)
    qd_max, qdd_max = tables.qd_max.repeat(2), tables.qdd_max.repeat(2)  # (14,) arm 1 then arm 2
    knots = _path_knots(xz[idx], vel[idx], dt)  # (E', T+1, 2) the path's, the same every pass
    retime = not retrack and base.tracking.scene is not None
    q_knots = _joint_knots(joints[idx, :t1]) if retime else None  # (E', T+1, 14) twice
    width = max(1, math.ceil(SMOOTH_S / dt))
    s = smooth_factors(segment_factors(joints[idx, :t1], dt, qd_max, qdd_max), width)  # (E', T)
    early = s.mean(1) > max_scale if max_scale > 0 else torch.zeros_like(todo[idx])  # (E',) too slow
    slow = idx[early]  # (E'',) envs rejected before any warp: the passes only raise the factors' mean
    if bool(early.any()):
        base.time_scale = base.time_scale.clone()
        base.time_scale[slow] = s[early].mean(1).to(base.time_scale.dtype)
        if bool(early.all()):
            return reject_slow(base, max_scale, slow, arms, t1 - 1)
        keep = ~early
        idx, s, knots = idx[keep], s[keep], tuple(k[keep] for k in knots)
        q_knots = tuple(k[keep] for k in q_knots) if q_knots is not None else None
    out = _warped(xz, base, idx, s, knots, q_knots, arms, tables, width)
    return reject_slow(out, max_scale, slow, arms, t1 - 1) if max_scale > 0 else out


def _warped(xz, base: Scaled, idx, s, knots, q_knots, arms: Arms, tables, width) -> Scaled:
    """``time_scale``'s passes: warp envs idx (E',) of base from their factors s (E', T) into the limits."""
    t1, joints, dt = xz.shape[1], base.tracking.q, arms.dt
    qd_max, qdd_max = tables.qd_max.repeat(2), tables.qdd_max.repeat(2)  # (14,) arm 1 then arm 2
    retime = q_knots is not None
    for p in range(PASSES):
        k, u, n = _warp_index(s, dt, t1)
        wx = _hermite(*knots, k, u).to(xz.dtype)  # (E', J+1, 2) warped path
        frames = wx.shape[1] + HOLD_FRAMES
        if retime:
            warped, tr = _hermite(*q_knots, k, u).to(joints.dtype), None  # (E', J+1, 14)
            q = hold(warped, frames)
        else:
            tr = _held(arms.track(wx, idx), frames)
            q = tr.q  # (E', J+1+H, 14) as checked
        q_excess, qd_ratio, qdd_ratio = joint_limits(q, tables, dt)  # (E',)
        ok = _within(q_excess, qd_ratio, qdd_ratio)
        if bool(ok.all()) or p == PASSES - 1:
            break
        s_new = smooth_factors(local_refine(s, segment_factors(q, dt, qd_max, qdd_max), k), width)
        if p == PASSES - 2:
            s_new = refine_factors(s_new, qd_ratio, qdd_ratio)
        s = torch.where(ok.unsqueeze(1), s, s_new)
    if tr is None:
        tr = _held(_retimed(warped, wx, base.tracking), frames)
    if idx.numel() == xz.shape[0]:  # every env re-timed: what runs is the last pass, as checked
        scale = n.double() / (t1 - 1)
        return Scaled(hold(wx, frames), tr, n, scale, base.requested, arms.check(tr), base.rejected)
    out_xz, out_tr = hold(base.xz, frames), _held(base.tracking, frames)
    if out_xz is base.xz:
        out_xz = out_xz.clone()
    out_xz[idx] = hold(wx, frames)
    for name in ("q", "tcp_w", "pos_residual", "rot_residual"):
        getattr(out_tr, name)[idx] = getattr(tr, name)
    last, scale = base.last.clone(), base.time_scale.clone()
    last[idx] = n
    scale[idx] = n.double() / (t1 - 1)
    return Scaled(out_xz, out_tr, last, scale, base.requested, arms.check(out_tr), base.rejected)


def reject_slow(plan: Scaled, max_scale: float, also: torch.Tensor, arms: Arms, t_last: int) -> Scaled:
    """``plan`` with every env slowed more than ``max_scale`` x (and envs ``also`` (E'',)) replaced by the
    arms standing still at their start until the commanded last frame ``t_last``; ``rejected`` marks
    them (the env adds the safety penalty); their ``time_scale`` stays the slow-down they needed.
    Why: one such env makes its whole batch run that long (a 251 s placement among 432 random CEM
    samples at std 1.5), and a motion that slow is no fling."""
    rejected = plan.time_scale > max_scale  # (E,)
    rejected[also] = True
    if not bool(rejected.any()):
        return dataclasses.replace(plan, rejected=rejected)
    xz, tr, r = plan.xz.clone(), plan.tracking, rejected.nonzero().squeeze(1)
    xz[r] = xz[r, :1]
    held = [x.clone() for x in (tr.q, tr.tcp_w, tr.pos_residual, tr.rot_residual)]
    for x in held:
        x[r] = x[r, :1]
    out_tr = Tracking(*held, scene=tr.scene)
    last = plan.last.clone()
    last[r] = t_last
    return dataclasses.replace(
        plan, xz=xz, tracking=out_tr, last=last, executed=arms.check(out_tr), rejected=rejected
    )

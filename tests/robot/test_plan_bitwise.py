"""The step's restructured non-cloth arithmetic against the plain formulations it replaced, bit for bit.

The references below are the straightforward versions: ``limit_use`` materialising every operand at the
trajectory's size, ``feasibility`` with ``torch.diff(x, n)`` per order, the Hermite re-timing by four
gathers, residuals taking log(R_r) twice, and ``time_scale`` checking every pass's full tracking (FK
residuals included) and the assembled result once more. The new code reads the same elements, runs the
same elementwise ops in the same order and skips only work whose result was never used, so
``time_scale``'s whole output, the check and the terminal coverage must equal them in every bit
(compared as integers, so that even the sign of a zero counts), in float32 (what the shipped policies
use) and float64.
"""

import dataclasses
import math
from types import SimpleNamespace

import pytest
import torch

from clothfling.motion.dmp import placement_trajectory
from clothfling.presets import env_preset
from clothfling.robot import dual_arm as da
from clothfling.robot import panda
from clothfling.robot import retime as lim
from clothfling.robot.feasibility import Feasibility
from clothfling.robot.limits import LIMIT_KINDS, Worst, limit_use
from clothfling.sim.base import grid_triangles
from clothfling.task import coverage as cov
from support.actions import dmp_action

torch.set_num_threads(1)
CFG = env_preset("quick")


def _ref_worst(ratio, value, limit, scale):
    e, t, _, k = ratio.shape
    if t == 0:
        ratio, value = ratio.new_zeros(e, 1, 2, k), value.new_zeros(e, 1, 2, k)
    r, i = ratio.flatten(1).max(1)

    def at(x):
        return x.expand(ratio.shape).flatten(1).gather(1, i[:, None])[:, 0]

    rest = i % (2 * k)
    joint = rest % k if k > 1 else torch.full_like(i, -1)
    over = (ratio > 1.0).flatten(2).any(2)
    first = torch.where(over.any(1), over.long().argmax(1), torch.full_like(i, -1))
    return Worst(r, at(scale) * (1 - r), at(value), at(limit), i // (2 * k), rest // k, joint, first)


def _ref_limit_use(q, qd, qdd, jerk, tcp_vel_w, tcp_acc_w, tab):
    mid, half = (tab.q_max + tab.q_min) / 2, (tab.q_max - tab.q_min) / 2
    q2 = q.reshape(q.shape[:2] + (2, 7))
    out = {"q": _ref_worst((q2 - mid).abs() / half, q2, mid + half * torch.sign(q2 - mid), half)}
    for name, x, table in (("qd", qd, tab.qd_max), ("qdd", qdd, tab.qdd_max), ("jerk", jerk, tab.jerk_max)):
        x2 = x.reshape(x.shape[:2] + (2, 7))
        out[name] = _ref_worst(x2.abs() / table, x2, table, table)
    for name, x, bound in (
        ("cart_speed", tcp_vel_w, tab.cart_speed_max),
        ("cart_acc", tcp_acc_w, tab.cart_acc_max),
    ):
        n = x.norm(dim=-1, keepdim=True)
        b = x.new_tensor([bound])
        out[name] = _ref_worst(n / b, n, b, b)
    return out


def _ref_feasibility(tr, cfg, band, min_height, dt):
    tab = panda.limits(tr.q.device, tr.q.dtype, cfg.model)
    qd, qdd, jerk = (torch.diff(tr.q, n=n, dim=1) / dt**n for n in (1, 2, 3))
    vel, acc = (torch.diff(tr.tcp_w, n=n, dim=1) / dt**n for n in (1, 2))
    worst = _ref_limit_use(tr.q, qd, qdd, jerk, vel, acc, tab)
    ratios = {f"{k}_ratio": worst[k].ratio for k in LIMIT_KINDS[1:]}
    excess = -worst["q"].margin
    limits_ok = excess <= 1e-9
    for v in ratios.values():
        limits_ok = limits_ok & (v <= 1.0)
    dist = (tr.tcp_w[:, :, 1] - tr.tcp_w[:, :, 0]).norm(dim=-1)
    max_pos, max_rot = tr.pos_residual.amax(1), tr.rot_residual.amax(1)
    return Feasibility(
        q_excess=excess,
        **ratios,
        max_pos_residual=max_pos,
        max_rot_residual=max_rot,
        distance_ok=((dist >= band[0]) & (dist <= band[1])).all(1),
        height_ok=(tr.tcp_w[..., 2] >= min_height).flatten(1).all(1),
        limits_ok=limits_ok,
        residual_ok=(max_pos <= cfg.max_pos_residual) & (max_rot <= cfg.max_rot_residual),
        worst=worst,
    )


def _ref_hermite(p, m, k, u):
    idx = k.unsqueeze(-1).expand(-1, -1, p.shape[-1])
    p0, p1, m0, m1 = p.gather(1, idx), p.gather(1, idx + 1), m.gather(1, idx), m.gather(1, idx + 1)
    u2, u3 = u * u, u * u * u
    return (2 * u3 - 3 * u2 + 1) * p0 + (u3 - 2 * u2 + u) * m0 + (3 * u2 - 2 * u3) * p1 + (u3 - u2) * m1


def _ref_residuals(q, abs_xz, scene):
    tool_w = panda.chain_pose(q.reshape(q.shape[:-1] + (2, 7)), scene.chain)
    p1, p2 = tool_w[..., 0, :3, 3], tool_w[..., 1, :3, 3]
    r1, r2 = tool_w[..., 0, :3, :3], tool_w[..., 1, :3, :3]
    r_r = r1.transpose(-1, -2) @ r2
    p_a, r_a, p_r = (p1 + p2) / 2, r1 @ da.so3_exp(da.so3_log(r_r) / 2), p2 - p1
    target = torch.stack([abs_xz[..., 0], torch.zeros_like(abs_xz[..., 0]), abs_xz[..., 1]], -1)
    e_pos = torch.maximum((target - p_a).norm(dim=-1), (scene.p_rel_w - p_r).norm(dim=-1))
    e_rot = torch.maximum(da.so3_log(scene.rot_w @ r_a.mT).norm(dim=-1), da.so3_log(r_r).norm(dim=-1))
    return tool_w[..., :3, 3], e_pos, e_rot


def _ref_time_scale(xz, vel, track, check, dt, qd_max, qdd_max, retrack):
    """``time_scale`` as it was: warp_path and warp_joints per pass, every pass's full tracking checked."""

    def warp(x, v, s):
        k, u, n = lim._warp_index(s, dt, x.shape[1])
        return _ref_hermite(x.double(), v.double() * dt, k, u).to(x.dtype), n, k

    def retimed(base, idx, s, wx):
        qb = base.q[idx, : s.shape[1] + 1]
        m = torch.empty_like(qb, dtype=torch.float64)
        qd = qb.double()
        m[:, 1:-1] = (qd[:, 2:] - qd[:, :-2]) / 2
        m[:, 0], m[:, -1] = qd[:, 1] - qd[:, 0], qd[:, -1] - qd[:, -2]
        k, u, _ = lim._warp_index(s, dt, qb.shape[1])
        q = _ref_hermite(qd, m, k, u).to(qb.dtype)
        tcp_w, e_pos, e_rot = _ref_residuals(q, wx.to(q.dtype), base.scene)
        return da.Tracking(q, tcp_w.to(base.tcp_w.dtype), e_pos, e_rot, base.scene)

    base = lim.untouched(xz, SimpleNamespace(track=track, check=check))  # the reference's own check
    todo = ~lim.within_limits(base.requested)
    if not bool(todo.any()):
        return base
    t1 = xz.shape[1]
    idx = todo.nonzero().squeeze(1)
    x, v = xz[idx], vel[idx]
    width = max(1, math.ceil(lim.SMOOTH_S / dt))
    s = lim.smooth_factors(lim.segment_factors(base.tracking.q[idx, :t1], dt, qd_max, qdd_max), width)
    for p in range(lim.PASSES):
        wx, n, k = warp(x, v, s)
        frames = wx.shape[1] + lim.HOLD_FRAMES
        tr = lim._held(track(wx, idx) if retrack else retimed(base.tracking, idx, s, wx), frames)
        f = check(tr)
        ok = lim.within_limits(f)
        if bool(ok.all()) or p == lim.PASSES - 1:
            break
        s_new = lim.smooth_factors(
            lim.local_refine(s, lim.segment_factors(tr.q, dt, qd_max, qdd_max), k), width
        )
        if p == lim.PASSES - 2:
            s_new = lim.refine_factors(s_new, f.qd_ratio, f.qdd_ratio)
        s = torch.where(ok.unsqueeze(1), s, s_new)
    out_xz, out_tr = lim.hold(base.xz, frames), lim._held(base.tracking, frames)
    if out_xz is base.xz:
        out_xz = out_xz.clone()
    out_xz[idx] = lim.hold(wx, frames)
    for name in ("q", "tcp_w", "pos_residual", "rot_residual"):
        getattr(out_tr, name)[idx] = getattr(tr, name)
    last = base.last.clone()
    last[idx] = n
    scale = last.double() / (t1 - 1)
    return lim.Scaled(out_xz, out_tr, last, scale, base.requested, check(out_tr), base.rejected)


def _tensors(x, name=""):
    """(name, tensor) of every tensor field of a dataclass tree (dicts included)."""
    if isinstance(x, torch.Tensor):
        yield name, x
    elif dataclasses.is_dataclass(x):
        for f in dataclasses.fields(x):
            yield from _tensors(getattr(x, f.name), f"{name}.{f.name}")
    elif isinstance(x, dict):
        for k, v in x.items():
            yield from _tensors(v, f"{name}[{k}]")


def _assert_bitwise(a, b):
    ta, tb = dict(_tensors(a)), dict(_tensors(b))
    assert ta.keys() == tb.keys()
    for k in ta:
        x, y = ta[k], tb[k]
        assert x.dtype == y.dtype and x.shape == y.shape, k
        if x.is_floating_point():
            x, y = (
                t.contiguous().view(torch.int32 if t.dtype == torch.float32 else torch.int64) for t in (x, y)
            )
        assert torch.equal(x, y), k


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("model", ["panda", "fr3"])
def test_limit_use_equals_the_plain_checker_bitwise(dtype, model):
    for e, t in ((32, 400), (5, 7), (3, 2), (2, 1)):
        g = torch.Generator().manual_seed(e)
        q = 2 * torch.randn(e, t, 14, generator=g, dtype=dtype)
        rates = [10 * torch.randn(e, max(t - n, 0), 14, generator=g, dtype=dtype) for n in (1, 2, 3)]
        cart = [torch.randn(e, max(t - n, 0), 2, 3, generator=g, dtype=dtype) for n in (1, 2)]
        tab = panda.limits(dtype=dtype, model=model)
        _assert_bitwise(limit_use(q, *rates, *cart, tab), _ref_limit_use(q, *rates, *cart, tab))


def test_hermite_and_residuals_equal_the_plain_ones_bitwise():
    g = torch.Generator().manual_seed(0)
    p, m = (torch.randn(7, 50, 14, generator=g, dtype=torch.float64) for _ in range(2))
    s = 1 + 2 * torch.rand(7, 49, generator=g, dtype=torch.float64)
    k, u, _ = lim._warp_index(s, 1 / 120, 50)
    _assert_bitwise(lim._hermite(p, m, k, u), _ref_hermite(p, m, k, u))
    scene = da.make_scene(CFG.robot)
    q = (scene.q_rest + 0.01 * torch.randn(7, 60, 14, generator=g).cumsum(1)).float()
    xz = torch.randn(7, 60, 2, generator=g)
    _assert_bitwise(da.residuals(q, xz, scene), _ref_residuals(q, xz, scene))


@pytest.mark.parametrize("dtype", ["float32", "float64"])
@pytest.mark.parametrize("retrack", [False, True])
def test_time_scale_and_its_check_equal_the_plain_ones_bitwise(dtype, retrack):
    """Random actions (all re-timed), the zero action and a feasible one (some envs kept as requested)."""
    robot, dt, rc = dataclasses.replace(CFG.robot, dtype=dtype), CFG.sim.frame_dt, CFG.reward
    scene = da.make_scene(robot)
    feasible = dmp_action((0.0, 0.85), (0.05, 0.8), 2.45)
    g = torch.Generator().manual_seed(1)
    batches = [
        0.5 * torch.randn(4, 55, generator=g),
        torch.stack([torch.zeros(55), feasible, torch.randn(55, generator=g)]),
    ]
    tab = panda.limits(dtype=getattr(torch, dtype))
    for a in batches:
        start = torch.tensor(robot.home_xz).expand(a.shape[0], 2).contiguous()
        q0 = da.start_posture(start, robot, scene)
        xz, vel = placement_trajectory(a, start, CFG.dmp, CFG.episode_s, dt)

        arms = lim.Arms(robot, scene, q0, rc.gripper_distance_band, rc.gripper_min_height, dt)

        def ref_check(tr):
            return _ref_feasibility(tr, robot, rc.gripper_distance_band, rc.gripper_min_height, dt)

        new = lim.time_scale(xz, vel, arms, retrack=retrack)
        qd, qdd = tab.qd_max.repeat(2), tab.qdd_max.repeat(2)
        ref = _ref_time_scale(xz, vel, arms.track, ref_check, dt, qd, qdd, retrack)
        _assert_bitwise(new, ref)
        _assert_bitwise(arms.check(new.tracking), ref_check(new.tracking))


def test_projected_coverage_and_overlap_share_one_raster_bitwise():
    rows, cols, e = 9, 6, 3
    tris = grid_triangles(rows, cols)
    g = torch.Generator().manual_seed(0)
    y, x = torch.meshgrid(torch.linspace(-0.2, 0.2, cols), torch.linspace(0.3, 0.8, rows), indexing="xy")
    flat = torch.stack([x.T.reshape(-1), y.T.reshape(-1), torch.zeros(rows * cols)], -1)
    pos = flat + 0.05 * torch.rand(e, rows * cols, 3, generator=g)
    area = torch.full((e,), 0.2)
    proj, over = cov.projected_coverage_and_overlap(pos, tris, area, cell=0.004)
    _assert_bitwise(proj, cov.coverage(pos, tris, area, height_aware=False, cell=0.004))
    _assert_bitwise(over, cov.overlap_ratio(pos, tris, cell=0.004))

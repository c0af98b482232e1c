"""Dual-arm absolute/relative IK: reachability of the DMP box, accuracy, limits, symmetry, batching."""

import dataclasses
import math

import numpy as np
import pytest
import torch
from pytransform3d.rotations import compact_axis_angle_from_matrix, matrix_from_compact_axis_angle

from clothfling.config import ConfigError, DmpCfg, RewardCfg, RobotCfg
from clothfling.robot import dual_arm as da
from clothfling.robot import panda
from clothfling.robot.feasibility import feasibility
from clothfling.robot.limits import limit_use

CFG = RobotCfg(dtype="float64")  # the accuracy checks run in float64; float32 has its own test
SCENE = da.make_scene(CFG)
F64 = torch.float64


def _check_pose(q: torch.Tensor, xz: torch.Tensor, pos_tol: float, rot_tol: float) -> None:
    """Both channels met: midpoint at (x, 0, z), TCPs 0.7 m apart along y, grippers down, limits kept."""
    tool_w, _ = da.arm_poses(q, SCENE)
    p_a, r_a, p_r, r_r = da.absolute_relative(tool_w)
    target = torch.stack([xz[..., 0], torch.zeros_like(xz[..., 0]), xz[..., 1]], -1)
    assert (p_a - target).norm(dim=-1).max() < pos_tol
    assert (p_r - torch.tensor([0.0, CFG.grip_separation, 0.0], dtype=F64)).norm(dim=-1).max() < pos_tol
    assert da.so3_log(r_r).norm(dim=-1).max() < rot_tol
    assert da.so3_log(r_a @ SCENE.rot_w.mT).norm(dim=-1).max() < rot_tol
    assert (tool_w[..., :3, 2] @ torch.tensor([0.0, 0.0, -1.0], dtype=F64)).min() > math.cos(rot_tol)
    lim = panda.limits()
    q2 = q.reshape(q.shape[:-1] + (2, 7))
    assert torch.all((q2 >= lim.q_min) & (q2 <= lim.q_max))


def _sweep(e: int, t: int = 360, seed: int = 0) -> torch.Tensor:
    """(E, T, 2) smooth absolute x-z trajectories inside the DMP box, TCP speed below ~0.6 m/s.

    Faster sweeps low over the table break the Panda's joint-2 limits (2.175 rad/s, 7.5 rad/s^2 on a
    ~0.35 m lever) long before the Cartesian ones (1.7 m/s, 13 m/s^2); the report flags those."""
    g = torch.Generator().manual_seed(seed)
    time = torch.arange(t, dtype=F64) / 120.0

    def rand(lo: float, hi: float) -> torch.Tensor:
        return lo + (hi - lo) * torch.rand(e, 1, generator=g, dtype=F64)

    f = rand(0.2, 0.4)
    x = rand(-0.05, 0.2) + rand(0.0, 0.1) * torch.sin(2 * math.pi * f * time)
    z = rand(0.35, 0.65) + rand(0.0, 0.2) * torch.sin(2 * math.pi * f * time + rand(0.0, 3.0))
    return torch.stack([x, z], -1)


def test_so3_log_exp_match_pytransform3d():
    w = torch.randn(50, 3, dtype=F64)
    w = w / w.norm(dim=-1, keepdim=True) * torch.rand(50, 1, dtype=F64) * 3.0  # angles below pi
    r = da.so3_exp(w)
    ref = np.stack([matrix_from_compact_axis_angle(v) for v in w.numpy()])
    assert np.allclose(r.numpy(), ref, atol=1e-12)
    back = np.stack([compact_axis_angle_from_matrix(m) for m in ref])
    assert np.allclose(da.so3_log(r).numpy(), back, atol=1e-9)
    assert torch.allclose(da.so3_log(da.so3_exp(1e-9 * w)), 1e-9 * w, atol=1e-20)


def test_dmp_workspace_box_is_reachable():
    """Every point of DmpCfg's x_range x z_range (y = 0), grippers down and 0.7 m apart, is solved."""
    dmp = DmpCfg()
    x = torch.linspace(*dmp.x_range, 8, dtype=F64)
    z = torch.linspace(*dmp.z_range, 12, dtype=F64)
    xz = torch.cartesian_prod(x, z)  # (96, 2)
    q = da.start_posture(xz, CFG, SCENE)
    _check_pose(q, xz, pos_tol=1e-3, rot_tol=0.01)


def test_start_pose_hangs_the_longest_cloth_clear_of_the_ground():
    q = da.start_posture(torch.tensor([CFG.home_xz], dtype=F64), CFG, SCENE)
    tool_w, _ = da.arm_poses(q, SCENE)
    assert tool_w[0, :, 2, 3].min() - 0.70 > 0.1
    assert torch.allclose(tool_w[0, :, 1, 3], torch.tensor([-0.35, 0.35], dtype=F64), atol=1e-3)
    # The rewards' x_origin (0) is the bases' world x.
    assert torch.allclose(SCENE.base_w[:, 0, 3], torch.zeros(2, dtype=F64))


def test_ik_converges_on_random_reachable_targets():
    dmp = DmpCfg()
    lo = torch.tensor([dmp.x_range[0], dmp.z_range[0]], dtype=F64)
    hi = torch.tensor([dmp.x_range[1], dmp.z_range[1]], dtype=F64)
    xz = lo + (hi - lo) * torch.rand(64, 2, dtype=F64)
    q = da.start_posture(xz, CFG, SCENE)
    _check_pose(q, xz, pos_tol=1e-3, rot_tol=0.01)


def test_tracking_is_accurate_and_feasible():
    xz = _sweep(16)
    tr = da.track(xz, CFG, scene=SCENE)
    assert tr.q.shape == (16, 360, 14) and tr.tcp_w.shape == (16, 360, 2, 3)
    assert tr.pos_residual.max() < 1e-3 and tr.rot_residual.max() < 0.01
    _check_pose(tr.q, xz, pos_tol=1e-3, rot_tol=0.01)
    rew = RewardCfg()
    rep = feasibility(tr, CFG, rew.gripper_distance_band, rew.gripper_min_height)
    assert rep.feasible.all() and rep.safe.all()
    # The ratios are the finite differences the docstring promises.
    qd = torch.diff(tr.q, dim=1) * 120.0 / panda.limits().qd_max.repeat(2)
    assert torch.allclose(rep.qd_ratio, qd.abs().flatten(1).amax(1))
    speed = torch.diff(tr.tcp_w, dim=1).norm(dim=-1) * 120.0
    assert torch.allclose(rep.cart_speed_ratio, speed.flatten(1).amax(1) / 1.7)


def test_feasibility_flags_unsafe_and_fast_motions():
    xz = _sweep(4, t=120)
    xz[1, :, 1] = 0.01  # absolute frame 1 cm over the table: below the minimum gripper height
    xz[2, 60:, 0] += 0.05  # a 5 cm step in one frame: 6 m/s
    tr = da.track(xz, CFG, scene=SCENE)
    rep = feasibility(tr, CFG, (0.65, 0.75), 0.02)
    assert rep.height_ok.tolist() == [True, False, True, True]
    assert rep.cart_speed_ratio[2] > 1.0 and not rep.limits_ok[2]
    assert rep.feasible[0] and rep.feasible[3]
    narrow = feasibility(tr, CFG, (0.71, 0.75), 0.0)
    assert not narrow.distance_ok.any()


def test_limit_use_names_the_worst_arm_joint_and_sample():
    """One synthetic spike per kind: limit_use finds its sample, arm and joint, with value and margin."""
    e, t = 2, 50
    q = torch.tensor(panda.Q_READY, dtype=F64).repeat(2).expand(e, t, 14).clone()  # (E, T, 14)
    qd, qdd, jerk = (torch.zeros(e, t, 14, dtype=F64) for _ in range(3))
    vel, acc = torch.zeros(e, t, 2, 3, dtype=F64), torch.zeros(e, t, 2, 3, dtype=F64)
    qd[1, 17, 7 + 4] = -3.0  # env 1, arm 2 joint 5: 3 rad/s against 2.61
    qdd[0, 5, 1] = 6.0  # env 0, arm 1 joint 2: 6 of 7.5 rad/s^2
    q[1, 30, 3] = -3.2  # env 1, arm 1 joint 4 below its -3.0718 bound
    vel[0, 40, 1] = torch.tensor([1.2, 0.0, 1.6], dtype=F64)  # 2 m/s at arm 2's TCP
    use = limit_use(q, qd, qdd, jerk, vel, acc, panda.limits())
    w = use["qd"]
    assert (int(w.sample[1]), int(w.arm[1]), int(w.joint[1])) == (17, 1, 4)
    assert float(w.value[1]) == -3.0 and float(w.ratio[1]) == pytest.approx(3.0 / 2.61)
    assert float(w.margin[1]) == pytest.approx(2.61 - 3.0)
    assert w.first_over.tolist() == [-1, 17]  # env 0 never exceeds; env 1 first (and only) at sample 17
    w = use["qdd"]
    assert (int(w.sample[0]), int(w.arm[0]), int(w.joint[0])) == (5, 0, 1) and float(w.ratio[0]) == 0.8
    w = use["q"]
    assert (int(w.sample[1]), int(w.arm[1]), int(w.joint[1])) == (30, 0, 3)
    assert float(w.limit[1]) == pytest.approx(-3.0718) and float(w.margin[1]) == pytest.approx(-0.1282)
    w = use["cart_speed"]
    assert (int(w.sample[0]), int(w.arm[0]), int(w.joint[0])) == (40, 1, -1)
    assert float(w.value[0]) == pytest.approx(2.0) and float(w.ratio[0]) == pytest.approx(2.0 / 1.7)
    fr3 = limit_use(q, qd, qdd, jerk, vel, acc, panda.limits(model="fr3"))
    assert float(fr3["cart_speed"].ratio[0]) == pytest.approx(2.0 / 3.0)  # FR3: 3 m/s
    assert float(fr3["qd"].ratio[1]) == pytest.approx(3.0 / 5.26)


def test_feasibility_reports_the_worst_place_at_the_control_rate():
    """feasibility's ratios are limit_use's on backward differences; the FR3 table is a keyword away."""
    tr = da.track(_sweep(2, t=120), CFG, scene=SCENE)
    rep = feasibility(tr, CFG, (0.65, 0.75), 0.02)
    qd = torch.diff(tr.q, dim=1) * 120.0  # (E, T-1, 14)
    w = rep.worst["qd"]
    for i in range(2):
        k, a, j = int(w.sample[i]), int(w.arm[i]), int(w.joint[i])
        assert float(qd[i, k, 7 * a + j]) == pytest.approx(float(w.value[i]))
        assert float(w.ratio[i]) == pytest.approx(float(rep.qd_ratio[i]))
    assert torch.equal(rep.q_excess, -rep.worst["q"].margin)
    fr3 = feasibility(tr, CFG, (0.65, 0.75), 0.02, model="fr3")
    assert torch.allclose(fr3.cart_speed_ratio * 3.0, rep.cart_speed_ratio * 1.7)


def test_joint_limits_hold_for_unreachable_targets():
    """Targets far out of reach: the IK saturates at the clamped limits and the residual reports it."""
    t = torch.linspace(0, 1, 90, dtype=F64)
    xz = torch.stack([0.3 * t, 0.85 + 0.8 * t], -1)[None].repeat(2, 1, 1)
    xz[1, :, 0] = -0.8 * t
    tr = da.track(xz, CFG, scene=SCENE)
    q2 = tr.q.reshape(2, 90, 2, 7)
    lim = panda.limits()
    assert torch.all((q2 >= lim.q_min) & (q2 <= lim.q_max))
    rep = feasibility(tr, CFG, (0.65, 0.75), 0.02)
    assert not rep.residual_ok.any() and rep.max_pos_residual.min() > 0.05


def test_symmetric_targets_give_mirrored_arms():
    tr = da.track(_sweep(4, t=120), CFG, scene=SCENE)
    assert torch.allclose(tr.q[..., 7:], panda.mirror(tr.q[..., :7]), atol=1e-9)
    assert torch.allclose(tr.tcp_w[:, :, 1, 1], -tr.tcp_w[:, :, 0, 1], atol=1e-9)


def test_batched_equals_per_env_loop():
    xz = _sweep(3, t=90, seed=3)
    batched = da.track(xz, CFG, scene=SCENE)
    for e in range(3):
        one = da.track(xz[e : e + 1], CFG, scene=SCENE)
        assert torch.allclose(batched.q[e], one.q[0], atol=1e-10)
        assert torch.allclose(batched.pos_residual[e], one.pos_residual[0], atol=1e-12)


def test_absolute_angular_velocity_is_exact_with_the_tool_frames():
    """With arm 2's tool turned 180 deg about z the tools coincide (kappa_12 = 0) and the Eq. 4 rows
    (w1 + w2) / 2 equal the rate of Eq. 3's R_a. Using the bare Franka TCPs (kappa_12 = pi) the
    half-way rotation flips and the formula is useless."""
    q = da.start_posture(torch.tensor([[0.0, 0.85], [0.15, 0.4]], dtype=F64), CFG, SCENE)
    qd = torch.randn(2, 14, dtype=F64)

    def omega_error(scene: da.Scene) -> torch.Tensor:
        h = 1e-6
        r_p = da.absolute_relative(da.arm_poses(q + h * qd, scene)[0])[1]
        r_m = da.absolute_relative(da.arm_poses(q - h * qd, scene)[0])[1]
        true = da.so3_log(r_p @ r_m.mT) / (2 * h)
        jac = da.arm_poses(q, scene)[1]
        eq4 = (jac[:, 0, 3:] @ qd[:, :7, None] + jac[:, 1, 3:] @ qd[:, 7:, None])[..., 0] / 2
        return (true - eq4).norm(dim=-1) / eq4.norm(dim=-1)

    assert omega_error(SCENE).max() < 1e-3  # first-order exact; kappa_12 ~ IK residual ~1e-4
    bare = dataclasses.replace(SCENE, tool=torch.eye(4, dtype=F64).repeat(2, 1, 1))
    assert omega_error(bare).min() > 0.1


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match=r"\(E, T, 2\)"):
        da.track(torch.zeros(2, 5, 3, dtype=F64), CFG)
    with pytest.raises(ValueError, match="q0"):
        da.track(torch.zeros(2, 5, 2, dtype=F64), CFG, q0=torch.zeros(2, 7, dtype=F64))
    with pytest.raises(ValueError, match="NaN"):
        da.start_posture(torch.full((1, 2), math.nan, dtype=F64), CFG)
    with pytest.raises(ConfigError, match="robot.base_y"):
        RobotCfg(base_y=0.2)
    with pytest.raises(ConfigError, match="robot.dtype"):
        RobotCfg(dtype="float16")


def test_float32_scene_tracks():
    cfg = RobotCfg(dtype="float32")
    tr = da.track(_sweep(2, t=60).float(), cfg)
    assert tr.q.dtype == torch.float32 and tr.pos_residual.max() < 1e-3

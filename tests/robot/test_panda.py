"""Panda DH model: ready pose, Jacobian vs finite differences, mirror symmetry, limits, input checks."""

import math

import pytest
import torch

from clothfling.robot import panda
from clothfling.robot.dual_arm import so3_log


def test_ready_pose_tcp():
    """Franka documents the ready-pose TCP at ~(0.307, 0, 0.487) m, pointing straight down."""
    tcp = panda.tcp_pose(torch.tensor([panda.Q_READY], dtype=torch.float64))[0]
    assert torch.allclose(tcp[:3, 3], torch.tensor([0.307, 0.0, 0.487], dtype=torch.float64), atol=1e-3)
    down = torch.diag(torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64))
    assert torch.allclose(tcp[:3, :3], down, atol=1e-12)
    assert torch.allclose(tcp[3], torch.tensor([0.0, 0, 0, 1], dtype=torch.float64))


def test_zero_pose_flange_height():
    """At q = 0 the arm is straight up with the offsets: TCP x = a4 + a5 + a7, z = d1 + d3 + d5 - d_tcp."""
    tcp = panda.tcp_pose(torch.zeros(1, 7, dtype=torch.float64))[0]
    x = 0.0825 - 0.0825 + 0.088
    z = 0.333 + 0.316 + 0.384 - 0.107 - 0.1034
    assert torch.allclose(tcp[:3, 3], torch.tensor([x, 0.0, z], dtype=torch.float64), atol=1e-12)


def test_jacobian_matches_central_differences():
    """Central differences with h = 1e-6 rad in float64 have truncation error ~h^2 |FK'''| ~ 1e-12
    (link lengths < 1 m) and round-off ~eps / h ~ 1e-10, so 1e-8 separates a correct Jacobian from
    any wrong column or sign (those err by ~0.1)."""
    q = torch.rand(16, 7, dtype=torch.float64) * 4 - 2
    jac = panda.jacobian(q)  # (16, 6, 7)
    h = 1e-6
    for j in range(7):
        dq = torch.zeros(7, dtype=torch.float64)
        dq[j] = h
        tp, tm = panda.tcp_pose(q + dq), panda.tcp_pose(q - dq)
        v = (tp[:, :3, 3] - tm[:, :3, 3]) / (2 * h)
        w = so3_log(tp[:, :3, :3] @ tm[:, :3, :3].mT) / (2 * h)  # spatial angular velocity
        assert torch.allclose(jac[:, :3, j], v, atol=1e-8), j
        assert torch.allclose(jac[:, 3:, j], w, atol=1e-8), j


def test_mirror_reflects_the_tcp_pose():
    """Reflecting the joints reflects the TCP across the base x-z plane: T' = M T M, M = diag(1,-1,1,1)."""
    q = torch.rand(32, 7, dtype=torch.float64) * 4 - 2
    m = torch.diag(torch.tensor([1.0, -1.0, 1.0, 1.0], dtype=torch.float64))
    assert torch.allclose(panda.tcp_pose(panda.mirror(q)), m @ panda.tcp_pose(q) @ m, atol=1e-12)
    assert torch.allclose(panda.mirror(panda.mirror(q)), q, atol=1e-15)


def test_batched_leading_dims_and_base_equal_per_row():
    q = torch.rand(4, 3, 7, dtype=torch.float64)
    base = torch.eye(4, dtype=torch.float64).repeat(3, 1, 1)
    base[:, :3, 3] = torch.tensor([[0.1, 0.2, 0.3], [0.0, -1.0, 0.5], [2.0, 0.0, 0.0]], dtype=torch.float64)
    out = panda.tcp_pose(q, base)  # (4, 3, 4, 4)
    for i in range(4):
        for k in range(3):
            ref = base[k] @ panda.tcp_pose(q[i, k][None])[0]
            assert torch.allclose(out[i, k], ref, atol=1e-14)


def test_chain_pose_and_jacobian_match_the_reference_fk():
    """The IK's folded chains (bmm) and the trajectory FK (structure of arrays) against base @ FK @ tool.

    float64: both only reorder products of the same factors, so they agree to ~1e-15 m; float32 to a
    few ulps of the ~1 m poses (1e-6).
    """
    base = torch.eye(4, dtype=torch.float64).repeat(2, 1, 1)
    base[:, :3, 3] = torch.tensor([[0.0, -0.4, 0.7], [0.0, 0.4, 0.7]], dtype=torch.float64)
    base[1, :3, :3] = torch.tensor([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    tool = torch.eye(4, dtype=torch.float64).repeat(2, 1, 1)
    tool[1, :2, :2] = -tool[1, :2, :2]  # 180 deg about the TCP z, as arm 2's tool
    q = torch.rand(5, 3, 2, 7, dtype=torch.float64) * 4 - 2  # (E, T, B, 7)
    ref = base @ panda.tcp_pose(q) @ tool  # (5, 3, 2, 4, 4)
    for dtype, tol in ((torch.float64, 1e-12), (torch.float32, 1e-6)):
        coef = panda.chain_coefficients(base, tool).to(dtype)
        pose = panda.chain_pose(q.to(dtype), coef)
        tcp, _ = panda.chain_pose_and_jacobian(q.to(dtype), coef)
        assert pose.shape == tcp.shape == (5, 3, 2, 4, 4) and pose.dtype == dtype
        assert torch.allclose(pose.double(), ref, atol=tol) and torch.allclose(tcp.double(), ref, atol=tol)


def test_float32_matches_float64():
    q = torch.rand(8, 7, dtype=torch.float64) * 4 - 2
    t64, j64 = panda.pose_and_jacobian(q)
    t32, j32 = panda.pose_and_jacobian(q.float())
    assert t32.dtype == torch.float32
    assert torch.allclose(t32.double(), t64, atol=1e-5)
    assert torch.allclose(j32.double(), j64, atol=1e-5)


def test_limits_are_franka_values():
    lim = panda.limits()
    assert lim.q_min.shape == (7,) and lim.jerk_max.shape == (7,)
    assert torch.all(lim.q_min < lim.q_max)
    ready = torch.tensor(panda.Q_READY, dtype=torch.float64)
    assert torch.all((ready > lim.q_min) & (ready < lim.q_max))
    assert lim.q_max[3].item() == pytest.approx(-0.0698) and lim.qd_max[6].item() == pytest.approx(2.61)
    assert lim.qdd_max[1].item() == pytest.approx(7.5) and lim.jerk_max[5].item() == pytest.approx(1e4)
    assert math.isclose(panda.CART_SPEED_MAX, 1.7)


def test_fr3_table_is_franka_values():
    """FR3 (Franka's FR3 docs): other position limits (joint 6 from 0.5445 rad), faster wrist joints,
    lower acceleration and jerk, faster but gentler Cartesian limits than the Panda."""
    fr3, pd = panda.limits(model="fr3"), panda.limits(model="panda")
    assert fr3.model == "fr3" and pd.model == "panda"
    assert fr3.q_min[5].item() == pytest.approx(0.5445) and fr3.q_max[6].item() == pytest.approx(3.0159)
    assert fr3.qd_max.tolist() == pytest.approx([2.62] * 4 + [5.26, 4.18, 5.26])
    assert fr3.qdd_max.tolist() == [10.0] * 7 and fr3.jerk_max.tolist() == [5000.0] * 7
    assert (fr3.cart_speed_max, fr3.cart_acc_max, fr3.cart_jerk_max) == (3.0, 9.0, 4500.0)
    assert (pd.cart_speed_max, pd.cart_acc_max, pd.cart_jerk_max) == (1.7, 13.0, 6500.0)
    assert torch.all(fr3.q_min < fr3.q_max)
    with pytest.raises(ValueError, match="choose one of panda, fr3"):
        panda.limits(model="ur5")


def test_bad_shape_raises():
    with pytest.raises(ValueError, match=r"\(\.\.\., 7\)"):
        panda.tcp_pose(torch.zeros(3, 6))
    with pytest.raises(ValueError, match="floating-point"):
        panda.jacobian(torch.zeros(3, 7, dtype=torch.int64))


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu():
    q = torch.rand(64, 7, dtype=torch.float64)
    assert torch.allclose(panda.jacobian(q.cuda()).cpu(), panda.jacobian(q), atol=1e-12)

"""Time-scaling re-times the base joint path instead of re-running the IK: what that costs in accuracy.

Measured on 32 random quick-preset actions (std 0.5 / 1.0 / 0.5, seeds 0-2): re-timing and re-tracking
both bring 32/32 within the limits; max position residual 0.22-0.32 mm re-timed vs 0.12-0.13 mm
re-tracked (tolerance 5 mm); mean slow-down 1.479 vs 1.467 (+0.8-1.2 %); IK time ~1/2 (the base track
is left).
"""

import pytest
import torch

from clothfling.motion.dmp import placement_trajectory
from clothfling.presets import env_preset
from clothfling.robot import dual_arm as da
from clothfling.robot import retime as lim

torch.set_num_threads(1)

CFG = env_preset("quick")
E = 6


@pytest.fixture(scope="module")
def both():
    """The same random placements time-scaled by re-timing and by re-tracking."""
    robot, dt = CFG.robot, CFG.sim.frame_dt
    scene = da.make_scene(robot)
    start = torch.tensor(robot.home_xz).expand(E, 2).contiguous()
    q0 = da.start_posture(start, robot, scene)
    a = 0.5 * torch.randn(E, 55, generator=torch.Generator().manual_seed(3))
    xz, vel = placement_trajectory(a, start, CFG.dmp, CFG.episode_s, dt)  # (E, T+1, 2)

    rc = CFG.reward
    arms = lim.Arms(robot, scene, q0, rc.gripper_distance_band, rc.gripper_min_height, dt)
    out = {m: lim.time_scale(xz, vel, arms, retrack=m) for m in (False, True)}
    return out, xz


def test_retimed_is_within_the_limits_and_tracks_the_path(both):
    out, xz = both
    base = lim.within_limits(out[False].requested)
    assert not bool(base.all())  # random actions at std 0.5 break the limits: the re-timing runs
    for m in (False, True):
        ex = out[m].executed
        assert bool(lim.within_limits(ex).all())
        assert bool(ex.residual_ok.all()) and bool(ex.safe.all())
        assert float(ex.max_pos_residual.max()) <= CFG.robot.max_pos_residual
    # Re-timed residuals stay near the re-tracked ones (both ~0.1-0.3 mm) and the durations agree.
    assert float(out[False].executed.max_pos_residual.max()) < 1e-3
    ratio = out[False].time_scale / out[True].time_scale
    assert float((ratio - 1).abs().max()) < 0.1


def test_retimed_residual_is_exact(both):
    """The residuals reported for the re-timed q are those of its FK against the warped path."""
    out, _ = both
    sc = out[False]
    tcp, e_pos, _ = da.residuals(sc.tracking.q, sc.xz.to(sc.tracking.q.dtype), sc.tracking.scene)
    assert torch.allclose(e_pos, sc.tracking.pos_residual, atol=1e-6)
    assert torch.allclose(tcp, sc.tracking.tcp_w, atol=1e-6)


def test_warp_joints_identity_and_knots():
    q = torch.randn(2, 9, 14, dtype=torch.float64).cumsum(1)
    dt = 0.01
    assert torch.allclose(lim.warp_joints(q, torch.ones(2, 8, dtype=torch.float64), dt), q)
    s2 = torch.full((2, 8), 2.0, dtype=torch.float64)
    out = lim.warp_joints(q, s2, dt)  # every second frame is a knot
    assert torch.allclose(out[:, ::2][:, :9], q)

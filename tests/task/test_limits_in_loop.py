"""The robot's joint limits in the loop (issue 15 item 3): time-scaling into them (Panda, or FR3 with
``robot.model``), and what it keeps."""

import dataclasses
import json

import pytest
import torch

from clothfling.cli.run import _resolved
from clothfling.config import ConfigError, EnvCfg, RobotCfg
from clothfling.motion.dmp import placement_trajectory
from clothfling.presets import env_preset, train_preset
from clothfling.rl.checkpoint import config_json, parse_config
from clothfling.robot import panda
from clothfling.robot import retime as lim
from clothfling.task.env import FlingEnv
from support.actions import dmp_action

torch.set_num_threads(1)

# A slow placement a Panda can run as commanded: from the start pose a few cm forward and down over 2.45 s.
FEASIBLE = dmp_action((0.0, 0.85), (0.05, 0.8), 2.45)
LENGTHS = torch.tensor([0.5, 0.65], dtype=torch.float64)


def _env(limits: str) -> FlingEnv:
    return FlingEnv(dataclasses.replace(env_preset("ci"), num_envs=2, limits=limits), lengths=LENGTHS)


@pytest.fixture(scope="module")
def runs():
    """The zero action (infeasible: a fast lay-down) and FEASIBLE, with the limits off and time-scaled."""
    actions = torch.stack([torch.zeros(55), FEASIBLE])
    out = {}
    for mode in ("off", "time-scale"):
        env = _env(mode)
        env.step(actions)
        out[mode] = env
    return actions, out


def test_config_choice():
    assert EnvCfg().limits == "time-scale"  # the default respects the limits; "off" is the paper's
    with pytest.raises(ConfigError, match=r"env\.limits"):
        EnvCfg(limits="clip")


def test_infeasible_is_time_scaled_into_the_limits(runs):
    _, out = runs
    off, scaled = out["off"].last, out["time-scale"].last
    assert not bool(lim.within_limits(off.requested)[0])  # the zero action breaks them as commanded
    assert off.requested.qd_ratio[0] > 2 and off.requested.qdd_ratio[0] > 5
    assert bool(lim.within_limits(scaled.executed).all())
    assert scaled.time_scale[0] > 1.0
    assert torch.equal(scaled.requested.qd_ratio, off.requested.qd_ratio)  # same request, same check
    assert (scaled.peak_tcp_speed[0] < off.peak_tcp_speed[0]).item()


def test_time_scaling_keeps_the_path(runs):
    """The executed absolute path visits the commanded one's points in order and ends where it ends."""
    actions, out = runs
    env = out["time-scale"]
    cfg = env.cfg
    commanded, _ = placement_trajectory(actions, env._start_xz, cfg.dmp, cfg.episode_s, cfg.sim.frame_dt)
    executed = env.last.abs_xz[0, : env.last.last_frame[0] + 1]  # (J+1, 2) [m]
    gap = torch.cdist(executed.double(), commanded[0].double()).amin(1)  # (J+1,) [m] to the nearest knot
    step = (commanded[0, 1:] - commanded[0, :-1]).norm(dim=-1).max()  # the widest knot spacing [m]
    assert gap.max() <= step / 2 + 1e-6
    assert torch.allclose(executed[-1], commanded[0, -1], atol=1e-6)


def test_feasible_is_untouched(runs):
    _, out = runs
    off, scaled = out["off"].last, out["time-scale"].last
    assert bool(lim.within_limits(off.requested)[1])
    assert scaled.time_scale[1].item() == 1.0 and scaled.last_frame[1] == off.last_frame[1]
    assert torch.equal(scaled.abs_xz[1, : off.abs_xz.shape[1]], off.abs_xz[1])
    assert torch.equal(scaled.final_positions[1], off.final_positions[1])
    assert scaled.total[1] == off.total[1]


def test_warp_path_identity_and_uniform_slow_down():
    dt = 0.01
    t = torch.arange(11, dtype=torch.float64) * dt
    xz = torch.stack([t, 0.5 * t**2], -1).unsqueeze(0)  # (1, 11, 2) [m]
    vel = torch.stack([torch.ones_like(t), t], -1).unsqueeze(0)  # (1, 11, 2) [m/s]
    same, n, _ = lim.warp_path(xz, vel, torch.ones(1, 10, dtype=torch.float64), dt)
    assert n.item() == 10 and torch.allclose(same, xz, atol=1e-12)
    slow, n, _ = lim.warp_path(xz, vel, torch.full((1, 10), 2.0, dtype=torch.float64), dt)
    assert n.item() == 20
    assert torch.allclose(slow[0, ::2], xz[0], atol=1e-12)  # every knot, at twice its time
    # Hermite with exact tangents reproduces the quadratic between the knots too
    tm = (torch.arange(21, dtype=torch.float64) * dt / 2).unsqueeze(-1)
    assert torch.allclose(slow[0], torch.cat([tm, 0.5 * tm**2], -1), atol=1e-12)


def test_smoothing_never_lowers_a_factor():
    s = torch.ones(2, 50, dtype=torch.float64)
    s[0, 10], s[1, 30:33] = 3.0, 2.0
    smooth = lim.smooth_factors(s, 12)
    assert (smooth >= s - 1e-12).all()
    assert (smooth[:, 1:] - smooth[:, :-1]).abs().max() < 0.5  # bounded change per segment


def test_refinements_raise_where_needed():
    s = torch.ones(1, 3, dtype=torch.float64)
    k = torch.tensor([[0, 0, 1, 1, 2, 2, 2]])  # (1, J+1) source segment of each warped frame
    need = torch.tensor([[1.0, 1.5, 1.0, 2.0, 1.2, 1.0]], dtype=torch.float64)  # (1, J) per warped segment
    assert torch.allclose(lim.local_refine(s, need, k), torch.tensor([[1.5, 2.0, 1.2]], dtype=torch.float64))
    up = lim.refine_factors(s, torch.tensor([1.2]), torch.tensor([2.25]))  # velocity 1.2x, acceleration 1.5^2
    assert torch.allclose(up, torch.full((1, 3), 1.5 / lim.TARGET_RATIO, dtype=torch.float64))
    assert torch.equal(lim.refine_factors(s, torch.tensor([0.5]), torch.tensor([0.5])), s)


def test_fr3_model_time_scales_into_the_fr3_tables(runs):
    """robot.model = "fr3": the zero action, which the Panda-scaled env runs over the FR3's 10 rad/s^2,
    is slowed until its joint path meets the FR3's velocity and acceleration tables at 120 Hz."""
    actions, out = runs
    cfg = dataclasses.replace(env_preset("ci"), num_envs=1)
    cfg = dataclasses.replace(cfg, robot=dataclasses.replace(cfg.robot, model="fr3"))
    env = FlingEnv(cfg, lengths=LENGTHS[:1])
    env.record_every = 1
    env.step(actions[:1])
    fr3, dt = panda.limits(dtype=torch.float64, model="fr3"), cfg.sim.frame_dt
    as_panda = out["time-scale"].last
    assert as_panda.executed.worst["qdd"].value[0].abs() > fr3.qdd_max[0]  # Panda-scaled: over the FR3's
    q = env.recording.q[:, 0].double()  # (F, 14) [rad] every frame of the episode, as commanded
    qd = (torch.diff(q, 1, dim=0) / dt).abs() / fr3.qd_max.repeat(2)
    qdd = (torch.diff(q, 2, dim=0) / dt**2).abs() / fr3.qdd_max.repeat(2)
    assert qd.max() <= 1.0 and qdd.max() <= 1.0  # against the table itself, not through the env's check
    r = env.last
    assert bool(lim.within_limits(r.executed).all()) and r.time_scale[0] > as_panda.time_scale[0]
    assert torch.allclose(r.executed.qdd_ratio.double(), qdd.max(), rtol=1e-3)


def test_robot_model_is_validated_and_old_configs_load_as_panda():
    with pytest.raises(ConfigError, match=r"robot\.model"):
        RobotCfg(model="ur5")
    data = json.loads(config_json(train_preset("ci")))
    del data["env"]["robot"]["model"]  # a run folder saved before the field existed
    assert parse_config(json.dumps(data)).env.robot.model == "panda"
    assert _resolved("ci", "full", robot="fr3").env.robot.model == "fr3"  # clothfling train --robot fr3


def test_too_slow_is_rejected_with_the_safety_penalty(runs):
    """env.max_time_scale: the zero action (~1.5x) is rejected at a 1.2x cap: the arms stand still for
    the commanded time, then release, with the -5 penalty; FEASIBLE (1x) runs exactly as uncapped."""
    actions, out = runs
    env = FlingEnv(dataclasses.replace(env_preset("ci"), num_envs=2, max_time_scale=1.2), lengths=LENGTHS)
    env.step(actions)
    capped, scaled = env.last, out["time-scale"].last
    assert capped.rejected.tolist() == [True, False] and not bool(scaled.rejected.any())
    assert 1.2 < capped.time_scale[0] <= scaled.time_scale[0]  # (a lower bound on) the slow-down it needed
    t_last = round(env.cfg.episode_s / env.cfg.sim.frame_dt)
    assert int(capped.last_frame[0]) == t_last
    assert torch.equal(capped.tcp_w[0], capped.tcp_w[0, :1].expand_as(capped.tcp_w[0]))  # stood still
    assert bool(capped.safety[0]) and not bool(scaled.safety[0])
    unpenalised = sum(capped.weighted[k][0] for k in capped.weighted)
    assert capped.total[0].item() == pytest.approx(
        float(unpenalised) - env.cfg.reward.safety_penalty, abs=1e-4
    )
    assert torch.equal(capped.final_positions[1], scaled.final_positions[1])
    assert capped.total[1] == scaled.total[1]


def test_the_cap_keeps_every_other_plan_bit_for_bit():
    """Random wide actions: the ones under the cap are planned exactly as without it, the rest are
    rejected, including those rejected before any warp (their first factors' mean is over the cap)."""
    env = FlingEnv(dataclasses.replace(env_preset("ci"), num_envs=1), lengths=LENGTHS[:1])
    e = 12
    a = 1.5 * torch.randn(e, 55, generator=torch.Generator().manual_seed(5))
    xz, vel = placement_trajectory(
        a, env._start_xz.expand(e, 2), env.cfg.dmp, env.cfg.episode_s, env._frame_dt
    )
    arms = dataclasses.replace(env._arms, q0=env.q0.expand(e, -1))
    free = lim.time_scale(xz, vel, arms)
    cap = float(free.time_scale.median())
    capped = lim.time_scale(xz, vel, arms, max_scale=cap)
    assert torch.equal(capped.rejected, free.time_scale > cap) and 0 < int(capped.rejected.sum()) < e
    assert torch.equal(capped.time_scale[~capped.rejected], free.time_scale[~capped.rejected])
    for i in (~capped.rejected).nonzero().squeeze(1).tolist():
        n = int(free.last[i]) + 1
        assert int(capped.last[i]) == n - 1
        assert torch.equal(capped.tracking.q[i, :n], free.tracking.q[i, :n])
        assert torch.equal(capped.xz[i, :n], free.xz[i, :n])
    assert bool(lim.within_limits(capped.executed).all())

"""Per-episode dynamics (issue 15 item 4): the fling flag and the peak TCP speed."""

import dataclasses
import math

import pytest
import torch

from clothfling.presets import env_preset
from clothfling.robot.dual_arm import track
from clothfling.task.env import FlingEnv
from clothfling.task.episode import FLING_AHEAD, FLING_HEIGHT, fling_flag, fling_measures, peak_speed
from support.actions import dmp_action

torch.set_num_threads(1)
BAND = 0.015  # [m] CoverageCfg.ground_band


# FlingBot's pull-back: hands high and forward, then a fast pull back and down, so the cloth streams out
# ahead of them in the air before it lands (measured on the ci preset: free corners 0.44 m ahead).
PULL_BACK_FLING = dmp_action((0.34, 0.94), (-0.19, 0.6), 0.7)


def corner_path(free_x: float, free_z: float, frames: int = 5) -> torch.Tensor:
    """(1, frames, 4, 3) [m] grasped corners fixed at x = 0, z = 0.8; free corners at (free_x, free_z)."""
    c = torch.zeros(1, frames, 4, 3)
    c[..., :2, 2] = 0.8
    c[..., 2:, 0], c[..., 2:, 2] = free_x, free_z
    return c


def test_fling_flag_definition():
    end = torch.tensor([4])
    assert fling_flag(corner_path(FLING_AHEAD + 0.01, FLING_HEIGHT + 0.01), end, BAND).item()
    assert not fling_flag(corner_path(FLING_AHEAD - 0.01, 0.5), end, BAND).item()  # not far enough ahead
    assert not fling_flag(corner_path(0.5, FLING_HEIGHT), end, BAND).item()  # not higher than 0.2 m
    one_behind = corner_path(0.5, 0.5)
    one_behind[:, :, 3, 0] = 0.1  # only one free corner ahead
    assert not fling_flag(one_behind, end, BAND).item()
    # ahead and high, but only after a free corner touched the ground band: a lay-down flicked up later
    late = corner_path(0.5, 0.5)
    late[:, :2, 2:, 0], late[:, :2, 2:, 2] = 0.0, 0.01
    late[:, 1, 3, 2] = 0.3  # one corner on the ground is enough
    assert not fling_flag(late, end, BAND).item()
    assert fling_flag(late[:, 2:], end, BAND).item()
    # frames after the env's own end do not count
    after = corner_path(0.0, 0.5)
    after[:, 4, 2:, 0] = 0.5
    assert fling_flag(after, torch.tensor([4]), BAND).item()
    assert not fling_flag(after, torch.tensor([3]), BAND).item()


def fling_margin(path: torch.Tensor, end: torch.Tensor, band: float) -> torch.Tensor:
    return fling_measures(path, end, band)[1]


def test_fling_margin_is_the_best_frames_smaller_gap():
    """Known corner paths: the margin is min(ahead gap, height gap) at the best counted frame."""
    end = torch.tensor([4])
    assert fling_margin(corner_path(0.5, 0.35), end, BAND).item() == pytest.approx(0.15)  # height binds
    assert fling_margin(corner_path(0.25, 0.6), end, BAND).item() == pytest.approx(0.05)  # ahead binds
    assert fling_margin(corner_path(0.1, 0.6), end, BAND).item() == pytest.approx(-0.1)  # a near miss
    best = corner_path(0.1, 0.6)
    best[:, 2, 2:, 0] = 0.3  # one frame gets 0.1 m past the ahead line
    assert fling_margin(best, end, BAND).item() == pytest.approx(0.1)
    late = corner_path(0.5, 0.5)
    late[:, :2, 2:, 2] = 0.01  # on the ground from the start: no counted frame
    assert fling_margin(late, end, BAND).item() == -math.inf
    for path in (corner_path(0.5, 0.35), corner_path(0.1, 0.6), best):  # the flag is margin >= 0
        assert fling_flag(path, end, BAND).item() == (fling_margin(path, end, BAND).item() >= 0)


def test_peak_speed_of_a_known_path():
    t = torch.arange(11, dtype=torch.float64) * 0.1  # (T,) [s]
    tcp = torch.zeros(1, 11, 2, 3, dtype=torch.float64)
    tcp[0, :, 0, 0] = 1.5 * t  # arm 1 at 1.5 m/s along x
    tcp[0, :, 1, 2] = 0.5 * t**2  # arm 2 accelerating along z: fastest 0.95 m/s (last backward difference)
    assert peak_speed(tcp, 0.1).item() == pytest.approx(1.5)
    tcp[0, :, 1, 2] = 2.0 * t**2  # now arm 2: (2.0 - 1.62) / 0.1 = 3.8 m/s
    assert peak_speed(tcp, 0.1).item() == pytest.approx(3.8)


@pytest.fixture(scope="module")
def flung():
    """The pull-back fling and the zero action (a lay-down), run as commanded (limits off)."""
    cfg = dataclasses.replace(env_preset("ci"), num_envs=2, limits="off")
    env = FlingEnv(cfg, lengths=torch.tensor([0.45, 0.6], dtype=torch.float64))
    env.step(torch.stack([PULL_BACK_FLING, torch.zeros(55)]))
    return env


def test_scripted_fling_sets_the_flag_and_lay_down_does_not(flung):
    r = flung.last
    assert r.fling.tolist() == [True, False]
    assert r.fling_margin[0] >= 0 > r.fling_margin[1]
    assert r.corners_path_w.shape == (2, r.end_frame.max().item() + 1, 4, 3)
    settle = round(flung.cfg.settle_s / flung.cfg.sim.frame_dt)
    assert r.end_frame.tolist() == (r.last_frame + settle).tolist()


def test_peak_tcp_speed_is_the_tracked_paths_finite_difference(flung):
    r = flung.last
    dt = flung.cfg.sim.frame_dt
    tr = track(r.abs_xz, flung.cfg.robot, flung.q0)  # the executed path, tracked again
    speed = torch.linalg.vector_norm(tr.tcp_w[:, 1:] - tr.tcp_w[:, :-1], dim=-1) / dt  # (E, T, 2) [m/s]
    assert torch.allclose(r.peak_tcp_speed, speed.flatten(1).amax(1), rtol=1e-4)
    assert torch.allclose(r.peak_tcp_speed, r.executed.cart_speed_ratio * 1.7, rtol=1e-4)
    assert (r.peak_tcp_speed > 1.0).all()  # both commanded motions are fast; the limits are off


def test_episode_coverage_within_mesh_area_plus_raster_error(flung):
    """Item 5 on simulated states: a fling and a lay-down end below their mesh-area bound."""
    from clothfling.task.coverage import raster_error_bound
    from clothfling.task.mesh import triangle_areas

    r, cc = flung.last, flung.cfg.coverage
    pos = r.final_positions  # (E, N, 3) [m]
    area = flung.lengths * flung.cfg.cloth.width  # (E,) [m^2] W x L
    assert torch.allclose(r.mesh_area_ratio.double(), triangle_areas(pos, flung.triangles).sum(1) / area)
    for height_aware, c in ((True, r.coverage_height_aware), (False, r.coverage_projected)):
        err = raster_error_bound(
            pos, flung.triangles, height_aware=height_aware, cell=cc.cell, ground_band=cc.ground_band
        )
        assert (c.double() <= r.mesh_area_ratio.double() + err / area).all()


def test_eval_json_reports_dynamics_limits_and_stretch():
    from clothfling.eval.evaluate import LIMIT_RATIOS, rollout_cloths, summarise
    from clothfling.eval.report import eval_markdown
    from clothfling.presets import train_preset

    cfg = train_preset("ci")
    rows = rollout_cloths(cfg, torch.tensor([0.5, 0.62], dtype=torch.float64), None, batch_envs=2)
    res = summarise(rows, method="full", checkpoint=None, seed=1_000_000, limits=cfg.env.limits)
    row = res["per_cloth"][0]
    assert isinstance(row["fling"], bool) and row["peak_tcp_speed"] > 0
    assert {f"limit_{k}" for k in LIMIT_RATIOS} <= set(row)
    assert all(r["within_limits"] and r["limit_qd_ratio"] <= 1 and r["limit_qdd_ratio"] <= 1 for r in rows)
    d = res["diagnostics"]
    assert d["limits"]["within_frac"] == 1.0 and res["limits"] == "time-scale"
    assert d["coverage_max"]["height_aware"] == max(r["coverage_height_aware"] for r in rows)
    assert d["mesh_area_ratio"]["max"] == pytest.approx(1.0, abs=0.05)  # the ci cloths hardly stretch
    assert {"mean", "std", "min", "frac_above_1"} == set(d["peak_tcp_speed"])
    md = eval_markdown(res)
    assert "peak TCP speed" in md and "fling flag on" in md and "time-scaled" in md

"""Terminal reward terms (Eq. 12-16) and the safety penalty on hand-made corner positions."""

import math

import pytest
import torch

from clothfling.config import ConfigError, RewardCfg
from clothfling.task.rewards import (
    TERMS,
    mean_particle_height,
    penalty,
    safety_violation,
    terminal_terms,
    total,
    weighted,
)

X0 = -0.2  # [m] robot base x


def rect_corners(x_grasp: float, x_free: float, width: float = 0.7, z: float = 0.0) -> torch.Tensor:
    """(4, 3) [m] corners of a flat rectangle: 0, 1 grasped at x_grasp, 2, 3 free at x_free."""
    h = width / 2
    return torch.tensor(
        [[x_grasp, -h, z], [x_grasp, h, z], [x_free, -h, z], [x_free, h, z]], dtype=torch.float64
    )


def test_each_term_on_a_flat_rectangle():
    c = rect_corners(0.1, 0.6).unsqueeze(0)  # (1, 4, 3): 0.7 wide, 0.5 long
    t = terminal_terms(c, torch.tensor([0.25], dtype=torch.float64), X0)
    assert set(t) == set(TERMS)
    assert t["area"].item() == pytest.approx(2 * 0.7 + 2 * 0.5 + 2 * math.hypot(0.7, 0.5), abs=1e-12)
    assert t["height"].item() == pytest.approx(1 / 1.25, abs=1e-12)
    assert t["corner_x"].item() == pytest.approx(0.8, abs=1e-12)  # both free corners 0.8 m past the base
    assert t["direction"].item() == pytest.approx(0.5, abs=1e-12)  # free minus grasped mean x


def test_direction_negative_when_laid_backwards_and_terms_use_only_their_corners():
    c = rect_corners(0.6, 0.1).unsqueeze(0)  # free corners nearer the robot than the grasped ones
    t = terminal_terms(c, torch.zeros(1, dtype=torch.float64), 0.0)
    assert t["direction"].item() == pytest.approx(-0.5, abs=1e-12)
    assert t["corner_x"].item() == pytest.approx(0.1, abs=1e-12)
    assert t["height"].item() == 1.0
    # moving a grasped corner in x changes direction (by -1/2 dx) but not corner_x
    c2 = c.clone()
    c2[0, 0, 0] += 0.2
    t2 = terminal_terms(c2, torch.zeros(1, dtype=torch.float64), 0.0)
    assert t2["corner_x"].item() == pytest.approx(t["corner_x"].item(), abs=1e-12)
    assert t2["direction"].item() == pytest.approx(t["direction"].item() - 0.1, abs=1e-12)


def test_weights_and_total():
    c = torch.stack([rect_corners(0.1, 0.6), rect_corners(0.0, 0.3, width=0.5, z=0.1)])  # (2, 4, 3)
    h = torch.tensor([0.0, 0.4], dtype=torch.float64)
    t = terminal_terms(c, h, X0)
    cfg = RewardCfg(w_area=2.0, w_height=3.0, w_corner_x=5.0, w_direction=7.0)
    w = weighted(t, cfg)
    for k, g in zip(TERMS, (2.0, 3.0, 5.0, 7.0), strict=True):
        assert torch.allclose(w[k], g * t[k])
    expected = 2 * t["area"] + 3 * t["height"] + 5 * t["corner_x"] + 7 * t["direction"]
    assert torch.allclose(total(t, cfg), expected)
    # the paper's weights 1, 1, 10, 15 on env 0: area 3.4602, height 1, corner_x 0.8, direction 0.5
    r0 = total(t, RewardCfg())[0].item()
    assert r0 == pytest.approx(2.4 + 2 * math.hypot(0.7, 0.5) + 1.0 + 8.0 + 7.5, abs=1e-12)


def test_batched_equals_per_env():
    gen = torch.Generator().manual_seed(0)
    c = torch.rand(6, 4, 3, generator=gen, dtype=torch.float64)
    h = torch.rand(6, generator=gen, dtype=torch.float64)
    t = terminal_terms(c, h, X0)
    for e in range(6):
        te = terminal_terms(c[e : e + 1], h[e : e + 1], X0)
        for k in TERMS:
            assert t[k].shape == (6,)
            assert torch.allclose(t[k][e : e + 1], te[k])


def tcp_track(t_steps: int = 10, dist: float = 0.7, z: float = 0.5) -> torch.Tensor:
    """(T, 2, 3) [m] both TCPs ``dist`` apart along y at height z."""
    p = torch.tensor([[0.3, -dist / 2, z], [0.3, dist / 2, z]], dtype=torch.float64)
    return p.expand(t_steps, 2, 3).clone()


def test_safety_violation_and_penalty():
    ok = tcp_track()
    too_far = tcp_track()
    too_far[4] = tcp_track(1, dist=0.76)[0]  # one step outside the 0.65-0.75 band
    too_near = tcp_track()
    too_near[9] = tcp_track(1, dist=0.64)[0]
    too_low = tcp_track()
    too_low[2, 1, 2] = 0.019  # one TCP under the 0.02 m floor at one step
    on_bounds = tcp_track(dist=0.75, z=0.02)  # exactly on the bounds is allowed
    tcp = torch.stack([ok, too_far, too_near, too_low, on_bounds])  # (5, T, 2, 3)
    cfg = RewardCfg()
    v = safety_violation(tcp, cfg)
    assert v.dtype == torch.bool
    assert v.tolist() == [False, True, True, True, False]
    assert penalty(v, cfg).tolist() == [0.0, -5.0, -5.0, -5.0, 0.0]
    assert penalty(v, RewardCfg(safety_penalty=2.5)).tolist() == [0.0, -2.5, -2.5, -2.5, 0.0]
    nan = tcp_track()
    nan[0, 0, 0] = float("nan")
    assert safety_violation(nan.unsqueeze(0), cfg).item()


def test_mean_particle_height_ignores_padding():
    pos = torch.zeros(2, 6, 3, dtype=torch.float64)
    pos[0, :, 2] = torch.tensor([0.1, 0.2, 0.3, 0.3, 0.3, 0.3])  # last 3 are padding copies
    pos[1, :, 2] = 0.05
    active = torch.tensor([[1, 1, 1, 0, 0, 0], [1, 1, 1, 1, 1, 1]], dtype=torch.bool)
    assert torch.allclose(mean_particle_height(pos, active), torch.tensor([0.2, 0.05], dtype=torch.float64))


def test_bad_inputs():
    with pytest.raises(ValueError, match="corners"):
        terminal_terms(torch.zeros(2, 3, 3), torch.zeros(2), 0.0)
    with pytest.raises(ValueError, match="mean_height"):
        terminal_terms(torch.zeros(2, 4, 3), torch.zeros(3), 0.0)
    with pytest.raises(ValueError, match="tcp_w"):
        safety_violation(torch.zeros(2, 5, 3), RewardCfg())
    with pytest.raises(KeyError, match="direction"):
        weighted({"area": torch.zeros(1), "height": torch.zeros(1), "corner_x": torch.zeros(1)}, RewardCfg())
    with pytest.raises(ConfigError, match="reward.gripper_distance_band"):
        RewardCfg(gripper_distance_band=(0.75, 0.65))
    with pytest.raises(ConfigError, match="reward.w_direction"):
        RewardCfg(w_direction=-1.0)

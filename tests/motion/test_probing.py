"""Probing motion: rest at both ends, Panda Cartesian limits, amplitudes, sample instants."""

import pytest
import torch

from clothfling.config import ConfigError, ProbeCfg
from clothfling.motion.probing import (
    PANDA_MAX_ACC,
    PANDA_MAX_SPEED,
    check_limits,
    probe_offset,
    probe_trajectory,
    sample_frames,
)

DT = 1.0 / 120.0


def test_starts_and_ends_at_rest_at_start():
    cfg = ProbeCfg()
    start = torch.tensor([[0.0, 0.85], [0.1, 0.8]], dtype=torch.float64)
    p = probe_trajectory(start, cfg, DT)  # (E, 361, 2)
    assert p.shape == (2, 361, 2)
    assert torch.allclose(p[:, 0], start) and torch.allclose(p[:, -1], start, atol=1e-12)
    h = 1e-4
    for t0 in (0.0 + h, cfg.duration - h):  # one-sided: velocity and acceleration ~0 at the ends
        t = torch.tensor([t0 - h, t0, t0 + h], dtype=torch.float64).clamp(0, cfg.duration)
        q = probe_offset(t, cfg)
        assert (q[2] - q[0]).abs().max() / (2 * h) < 1e-6
        assert (q[2] - 2 * q[1] + q[0]).abs().max() / h**2 < 1e-3


def test_within_panda_limits_and_amplitudes():
    cfg = ProbeCfg()
    speed, acc = check_limits(cfg)
    assert 0.1 < speed < PANDA_MAX_SPEED and 1.0 < acc < PANDA_MAX_ACC
    p = probe_trajectory(torch.zeros(1, 2), cfg, DT)[0]
    assert p[:, 0].abs().max() == pytest.approx(cfg.shake_amplitude, rel=0.05)
    assert -p[:, 1].max() < 1e-7 and -p[:, 1].min() == pytest.approx(cfg.dip_amplitude, rel=0.02)


def test_a_pause_holds_still_after_the_motion_and_the_motion_keeps_its_shape():
    cfg, paused = ProbeCfg(), ProbeCfg(pause_s=1.0)
    t = torch.arange(0.0, 3.0 + 1e-9, 1e-3, dtype=torch.float64)
    off = probe_offset(t, paused)  # (K, 2)
    assert off[t >= 2.0].abs().max() < 1e-12 and off[t < 2.0].abs().max() > 0.09
    h = 1e-4  # at rest where the motion ends: velocity and acceleration ~0
    q = probe_offset(torch.tensor([2.0 - 2 * h, 2.0 - h, 2.0], dtype=torch.float64), paused)
    assert (q[2] - q[1]).abs().max() / h < 1e-6 and (q[2] - 2 * q[1] + q[0]).abs().max() / h**2 < 1e-3
    # the paused probe is the paper's probe of a 2 s duration, then rest
    short = ProbeCfg(duration=2.0, n_samples=6)
    assert torch.equal(off[t <= 2.0], probe_offset(t[t <= 2.0], short))
    assert torch.equal(probe_offset(t, ProbeCfg(pause_s=0.0)), probe_offset(t, cfg))
    speed, acc = check_limits(paused)
    assert speed < PANDA_MAX_SPEED and acc < PANDA_MAX_ACC


@pytest.mark.parametrize(
    ("kwargs", "field"), [({"pause_s": 3.0}, "probe.pause_s"), ({"pause_s": 2.2}, "probe.ramp_s")]
)
def test_a_pause_leaves_room_for_the_ramps(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        ProbeCfg(**kwargs)


def test_too_violent_probe_is_rejected():
    with pytest.raises(ConfigError, match="shake_amplitude"):
        probe_trajectory(torch.zeros(1, 2), ProbeCfg(shake_amplitude=0.3, shake_hz=3.0), DT)


def test_sample_frames():
    idx = sample_frames(ProbeCfg(), DT)
    assert idx.tolist() == [24, 72, 120, 168, 216, 264, 312, 360]  # 0.2, 0.6, ..., 3.0 s at 2.5 Hz
    with pytest.raises(ConfigError, match="n_samples"):
        ProbeCfg(n_samples=9)


def test_plot_motion_writes_png(tmp_path):
    from clothfling.eval.plots import plot_motion

    t = torch.arange(361) * DT
    xz = probe_trajectory(torch.tensor([[0.0, 0.85]]), ProbeCfg(), DT)[0]
    q = torch.sin(t[:, None] * torch.arange(1, 15))  # (T, 14)
    for qq, name in ((q, "with_q.png"), (None, "xz.png")):
        out = plot_motion(t, xz, qq, tmp_path / name)
        data = out.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    with pytest.raises(ValueError, match="q must be"):
        plot_motion(t, xz, q[:, :7], tmp_path / "bad.png")

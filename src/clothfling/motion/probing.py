"""The scripted probing motion (paper Section IV-D) and its 2.5 Hz observation samples.

A horizontal shake x = A_x sin(2 pi f t) e(t) plus one vertical dip z = -A_z sin^2(pi t / T) e(t) of the
absolute frame around its start position, for T = ProbeCfg.duration. The envelope e(t) is a product of
two quintic smoothsteps (ramp up over ramp_s, down over the last ramp_s); e, e' and e'' vanish at both
ends, so the motion starts and ends at rest (zero velocity and acceleration) at the start position, as
libfranka requires. With ``pause_s`` the motion (T = duration - pause_s) ends early and the hands hold
still for the rest of the probe. The offset is the same for every env; only the start differs.
"""

from __future__ import annotations

import math

import torch

from clothfling.config import ConfigError, ProbeCfg

PANDA_MAX_SPEED = 1.7
"""Panda Cartesian translation speed limit [m/s]."""
PANDA_MAX_ACC = 13.0
"""Panda Cartesian translation acceleration limit [m/s^2]."""


def _smoothstep(u: torch.Tensor) -> torch.Tensor:
    """Quintic 10u^3 - 15u^4 + 6u^5 on [0, 1], clamped outside."""
    u = u.clamp(0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u**2)


def probe_offset(t: torch.Tensor, cfg: ProbeCfg) -> torch.Tensor:
    """Offset (K, 2) [m] (world x, z) of the absolute frame from its start at times t (K,) [s]."""
    moving = cfg.duration - cfg.pause_s  # [s] the hands hold still after this
    env = _smoothstep(t / cfg.ramp_s) * _smoothstep((moving - t) / cfg.ramp_s)  # (K,) 0 from ``moving`` on
    x = cfg.shake_amplitude * torch.sin(2 * math.pi * cfg.shake_hz * t) * env
    z = -cfg.dip_amplitude * torch.sin(math.pi * t / moving) ** 2 * env
    return torch.stack((x, z), -1)


def _frames(cfg: ProbeCfg, frame_dt: float) -> int:
    """Frames in the probing motion; duration must be a whole number of frames."""
    n = round(cfg.duration / frame_dt)
    if n < 1 or abs(n * frame_dt - cfg.duration) > 1e-6 * cfg.duration:
        raise ConfigError(f"probe.duration = {cfg.duration} s is not a whole number of {frame_dt} s frames")
    return n


def check_limits(cfg: ProbeCfg, dt: float = 1e-3) -> tuple[float, float]:
    """Peak speed [m/s] and acceleration [m/s^2] of the probe (finite differences at dt); raise if over."""
    t = torch.arange(0.0, cfg.duration + dt / 2, dt, dtype=torch.float64)
    p = probe_offset(t, cfg)  # (K, 2)
    v = (p[2:] - p[:-2]) / (2 * dt)
    a = (p[2:] - 2 * p[1:-1] + p[:-2]) / dt**2
    speed, acc = float(v.norm(dim=-1).max()), float(a.norm(dim=-1).max())
    if speed > PANDA_MAX_SPEED or acc > PANDA_MAX_ACC:
        raise ConfigError(
            f"probe.shake_amplitude / shake_hz / dip_amplitude / ramp_s give {speed:.2f} m/s and "
            f"{acc:.1f} m/s^2; "
            f"the Panda allows {PANDA_MAX_SPEED} m/s and {PANDA_MAX_ACC} m/s^2"
        )
    return speed, acc


def probe_trajectory(start_xz: torch.Tensor, cfg: ProbeCfg, frame_dt: float) -> torch.Tensor:
    """Probe positions (E, T + 1, 2) [m], world x-z, at t = k frame_dt, from start_xz (E, 2)."""
    if start_xz.ndim != 2 or start_xz.shape[1] != 2:
        raise ValueError(f"start_xz must be (E, 2); got {tuple(start_xz.shape)}")
    check_limits(cfg)
    n = _frames(cfg, frame_dt)
    t = torch.arange(n + 1, dtype=torch.float64) * frame_dt  # (T+1,) [s]
    off = probe_offset(t, cfg).to(device=start_xz.device, dtype=start_xz.dtype)  # (T+1, 2)
    return start_xz[:, None, :] + off[None]


def sample_times(cfg: ProbeCfg) -> torch.Tensor:
    """Observation instants (n_samples,) [s], end-aligned at sample_hz: 0.2, 0.6, ..., 3.0 s by default.

    End-aligned because t = 0 is the hanging rest state (no information), while the last sample at the
    end of the probe still sees the corners swing out, which carries the damping.
    """
    k = torch.arange(cfg.n_samples, dtype=torch.float64)
    return cfg.duration - (cfg.n_samples - 1 - k) / cfg.sample_hz


def sample_frames(cfg: ProbeCfg, frame_dt: float) -> torch.Tensor:
    """Frame indices (n_samples,) of the observation samples in the (T + 1)-frame probe: 24, 72, ..., 360."""
    n = _frames(cfg, frame_dt)
    idx = torch.round(sample_times(cfg) / frame_dt).long()
    if int(idx[0]) < 0 or int(idx[-1]) > n:
        raise ConfigError(
            f"probe.n_samples = {cfg.n_samples} at {cfg.sample_hz} Hz does not fit {cfg.duration} s"
        )
    return idx

"""Batched planar DMP (paper Eq. 5-8), the action map, and the placement trajectory.

Transformation system (Eq. 5-6), per axis, with the paper's scaling of the forcing term by g - y0:

    tau * dz/dt = alpha_z (beta_z (g - y) - z) + (g - y0) f(x),    tau * dy/dt = z,    beta_z = alpha_z / 4

Canonical system (Eq. 7): tau * dx/dt = -alpha_x x, solved in closed form x(t) = exp(-alpha_x t / tau),
with alpha_x = ln 100 so that x(tau) = 0.01. Forcing term f(x) = x * sum_i psi_i(x) w_i / sum_i psi_i(x)
with M Gaussian RBFs psi_i(x) = exp(-h_i (x - c_i)^2) whose centres are evenly spaced in *time*,
c_i = exp(-alpha_x i / (M - 1)), and whose widths make neighbours overlap at ``basis_overlap``
(h_i = -ln(overlap) / (c_{i+1} - c_i)^2, the last equal to the one before). These are the conventions of
``movement_primitives``; its forcing term lacks the (g - y0) factor, so its weights equal ours times g - y0.

Integrator and phase convention: classical RK4 on the first-order system (y, dy/dt), with
``integration_substeps`` steps per frame, evaluating the phase at the exact stage times (t, t + h/2, t + h).
``movement_primitives`` (0.9.1, the test-only reference) uses the same RK4 algebra, RBFs and time grid
t = k dt, one step per output sample, but its ``dmp_step_rk4(last_t, t)`` takes the phase at
(t, t + dt/2, t + dt): one output step ahead of the state. Measured at 120 Hz on 200 draws with
w ~ N(0, 100^2) and tau in [1.1, 2.75] s, that lead alone moves its trajectories by 0.93 % of their
range (median; 2.7 % max) from ours; with its phase clock shifted back one step the two agree to 5e-15
of the range at one substep and 1.5e-6 at our two (``tests/motion/test_dmp.py``). Its
``arange(0, tau + dt, dt)`` holds one sample more than round(tau / dt) + 1 in about half the draws;
compare the common samples.

For t > tau the system keeps integrating: x keeps decaying towards 0, the forcing term vanishes and
the critically damped spring converges to g without overshoot, so the motion "holds" at g smoothly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from clothfling.config import ConfigError, DmpCfg

ACTION_DIM_FIXED = 5
"""Scalars in the action besides the weights: y0 (2), g (2), tau (1)."""


def action_dim(cfg: DmpCfg) -> int:
    """Length of the action vector, Eq. 8: 2 + 2 + 2 M + 1 (55 for M = 25)."""
    return ACTION_DIM_FIXED + 2 * cfg.n_weights


@dataclass
class DmpParams:
    """Decoded physical DMP parameters for E envs (world frame, x-z plane)."""

    y0: torch.Tensor  # (E, 2) [m] DMP start, world x-z
    g: torch.Tensor  # (E, 2) [m] DMP goal, world x-z
    w: torch.Tensor  # (E, 2, M) [-] forcing weights per axis (paper scaling)
    tau: torch.Tensor  # (E,) [s] DMP duration


def basis_centres_widths(cfg: DmpCfg, device=None, dtype=torch.float32) -> tuple[torch.Tensor, torch.Tensor]:
    """RBF centres c (M,) in phase and widths h (M,), movement_primitives' convention."""
    m = cfg.n_weights
    i = torch.arange(m, dtype=torch.float64)
    c = torch.exp(-cfg.alpha_x * i / (m - 1))  # (M,)
    h = torch.empty(m, dtype=torch.float64)
    h[:-1] = -math.log(cfg.basis_overlap) / (c[1:] - c[:-1]) ** 2
    h[-1] = h[-2]
    return c.to(device=device, dtype=dtype), h.to(device=device, dtype=dtype)


def forcing(x: torch.Tensor, w: torch.Tensor, c: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
    """f(x) for phases x (E, K) and weights w (E, D, M) -> (E, K, D), without the (g - y0) factor.

    The exponent is capped at 60 so far-away kernels give e^-60 instead of denormals, which are
    ~10x slower on CPUs; their weight in the normalised sum is negligible either way.
    """
    psi = torch.exp(-(h * (x[..., None] - c) ** 2).clamp_max(60.0))  # (E, K, M)
    psi = psi / psi.sum(-1, keepdim=True)  # (E, K, M) normalised
    return torch.bmm(psi, w.transpose(1, 2)) * x[..., None]  # (E, K, D)


def _check_shapes(y0, g, w, tau) -> None:
    """Raise a clear error unless y0, g (E, D), w (E, D, M), tau (E,) agree."""
    if y0.ndim != 2 or g.shape != y0.shape:
        raise ValueError(f"y0 and g must both be (E, D); got {tuple(y0.shape)} and {tuple(g.shape)}")
    if w.ndim != 3 or w.shape[:2] != y0.shape:
        raise ValueError(f"w must be (E, D, M) = ({y0.shape[0]}, {y0.shape[1]}, M); got {tuple(w.shape)}")
    if tau.shape != y0.shape[:1]:
        raise ValueError(f"tau must be (E,) = ({y0.shape[0]},); got {tuple(tau.shape)}")
    if not bool((tau > 0).all()):
        raise ValueError("tau must be > 0 s in every env")


def rollout(
    y0: torch.Tensor,
    g: torch.Tensor,
    w: torch.Tensor,
    tau: torch.Tensor,
    dt: float,
    n_steps: int,
    cfg: DmpCfg | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Integrate the DMP from rest at y0 -> positions and velocities (E, n_steps + 1, D) at t = k dt.

    y0, g (E, D) [m]; w (E, D, M); tau (E,) [s]. RK4 with ``cfg.integration_substeps`` substeps per dt;
    the forcing is evaluated for all frames and stage times at once and each substep is one batched
    2x2 update (RK4 is linear here), which keeps the Python loop short.
    """
    cfg = cfg or DmpCfg()
    _check_shapes(y0, g, w, tau)
    if w.shape[2] != cfg.n_weights:
        raise ValueError(f"w has {w.shape[2]} weights per axis; dmp.n_weights = {cfg.n_weights}")
    if not (dt > 0 and n_steps >= 0):
        raise ValueError(f"need dt > 0 and n_steps >= 0; got dt = {dt}, n_steps = {n_steps}")
    s = cfg.integration_substeps
    h = dt / s
    c, hw = basis_centres_widths(cfg, y0.device, y0.dtype)
    tau_c = tau[:, None]  # (E, 1)
    k_y = cfg.alpha_z * (cfg.alpha_z / 4.0) / tau_c**2  # (E, 1) [1/s^2] spring
    k_v = cfg.alpha_z / tau_c  # (E, 1) [1/s] damper
    scale = (g - y0)[:, None, :] / tau_c[:, :, None] ** 2  # (E, 1, D) [m/s^2] (g - y0) / tau^2
    stage_t = torch.arange(2 * s + 1, device=y0.device, dtype=y0.dtype) * (h / 2)  # (2S+1,) [s]

    # The phase is closed-form at every stage time, so the forcing of all steps is one batched call.
    e, n_d = y0.shape
    k_dt = torch.arange(n_steps, device=y0.device, dtype=y0.dtype)[:, None] * dt  # (K, 1) [s]
    x_all = torch.exp(-cfg.alpha_x * (k_dt + stage_t).reshape(1, -1) / tau_c)  # (E, K (2S+1))
    f_all = (forcing(x_all, w, c, hw) * scale).reshape(e, n_steps, 2 * s + 1, n_d)  # (E, K, 2S+1, D)
    # One RK4 substep is linear in (y - g, v, f0, f1, f2) with per-env coefficients: get them by
    # stepping the 5 unit inputs (float64), then each substep is one batched 2x2 update.
    coef = _rk4_coefficients(k_y.double(), k_v.double(), h).to(y0.dtype)  # (E, 2, 5)
    stages = torch.stack([f_all[:, :, 2 * j : 2 * j + 3] for j in range(s)], 2)  # (E, K, S, 3, D)
    drive = torch.einsum("eab,eksbd->eksad", coef[:, :, 2:], stages)  # (E, K, S, 2, D)
    m = coef[:, :, :2].contiguous()  # (E, 2, 2)
    state = torch.stack([y0 - g, torch.zeros_like(y0)], 1)  # (E, 2, D): y - g [m], v [m/s]
    out = [state]
    for k in range(n_steps):
        for j in range(s):
            state = torch.baddbmm(drive[:, k, j], m, state)
        out.append(state)
    traj = torch.stack(out, 1)  # (E, n_steps + 1, 2, D)
    return traj[:, :, 0] + g[:, None], traj[:, :, 1]  # (E, n_steps + 1, D) [m], [m/s]


def _rk4_coefficients(k_y: torch.Tensor, k_v: torch.Tensor, h: float) -> torch.Tensor:
    """(E, 2, 5): one RK4 substep of y'' = -k_y (y - g) - k_v y' + f as a map of (y - g, v, f0, f1, f2)
    (f at the substep's start, middle, end; k_y, k_v (E, 1)) to the new (y - g, v)."""
    basis = torch.eye(5, dtype=k_y.dtype, device=k_y.device).expand(k_y.shape[0], 5, 5)  # (E, 5, 5)
    y, v, f0, f1, f2 = basis.unbind(1)  # (E, 5) each: the five unit inputs side by side

    def acc(y, v, f):
        return -k_y * y - k_v * v + f

    a1 = acc(y, v, f0)
    v2 = v + 0.5 * h * a1
    a2 = acc(y + 0.5 * h * v, v2, f1)
    v3 = v + 0.5 * h * a2
    a3 = acc(y + 0.5 * h * v2, v3, f1)
    v4 = v + h * a3
    a4 = acc(y + h * v3, v4, f2)
    y_new = y + (h / 6.0) * (v + 2 * v2 + 2 * v3 + v4)
    v_new = v + (h / 6.0) * (a1 + 2 * a2 + 2 * a3 + a4)
    return torch.stack([y_new, v_new], 1)


def integrate(
    y0: torch.Tensor,
    g: torch.Tensor,
    w: torch.Tensor,
    tau: torch.Tensor,
    dt: float,
    n_steps: int,
    cfg: DmpCfg | None = None,
) -> torch.Tensor:
    """DMP positions (E, n_steps + 1, D) [m] at t = 0, dt, ..., n_steps dt; see ``rollout``."""
    return rollout(y0, g, w, tau, dt, n_steps, cfg)[0]


def _field_name(i: int, m: int) -> str:
    """Name of action index i in the Eq. 8 layout (weights interleaved per kernel: w_i = (w_ix, w_iz))."""
    if i < 4:
        return ("y0_x", "y0_z", "g_x", "g_z")[i]
    if i < 4 + 2 * m:
        k, axis = divmod(i - 4, 2)
        return f"w_{k + 1}_{'xz'[axis]}"
    return "tau"


def check_action(a: torch.Tensor, cfg: DmpCfg) -> None:
    """Raise ValueError unless a is (E, 55) and finite, naming the first bad action index."""
    n = action_dim(cfg)
    if a.ndim != 2 or a.shape[1] != n:
        raise ValueError(
            f"action must be (E, {n}) = [y0 (2), g (2), w ({cfg.n_weights} x 2), tau]; got {tuple(a.shape)}"
        )
    bad = ~torch.isfinite(a)  # (E, 55)
    if bool(bad.any()):
        env, idx = (int(v) for v in bad.nonzero()[0])
        raise ValueError(
            f"action[{env}, {idx}] ({_field_name(idx, cfg.n_weights)}) = {a[env, idx].item()} "
            "is not finite; every action entry must be a finite real number"
        )


def _box(raw: torch.Tensor, lo: float, hi: float, zero: float | None = None) -> torch.Tensor:
    """Map an unbounded raw value into [lo, hi]; 0 gives ``zero`` (default the midpoint), clamped."""
    u = 0.5 if zero is None else (zero - lo) / (hi - lo)
    return (lo + (hi - lo) * _sigmoid(raw + math.log(u / (1.0 - u)))).clamp(lo, hi)


def _sigmoid(x: torch.Tensor) -> torch.Tensor:
    """1 / (1 + exp(-x)): torch's CPU sigmoid rounds differently in its vector loop and its scalar tail
    (torch 2.13, measured), so one env's action would depend on the batch's size; exp does not."""
    return torch.exp(-x).add_(1.0).reciprocal_()


def decode_action(a: torch.Tensor, cfg: DmpCfg) -> DmpParams:
    """Policy output a (E, 55), unbounded -> physical DMP parameters.

    Layout (Eq. 8): a[0:2] y0, a[2:4] g, a[4:54] weights interleaved per kernel (w_1x, w_1z, w_2x, ...),
    a[54] tau. y0 and g go to the workspace box through a sigmoid, weights to weight_scale * tanh,
    tau to tau_range through a sigmoid. The zero action is y0_zero -> g_zero, zero weights, mid tau.
    """
    check_action(a, cfg)
    m = cfg.n_weights
    (xl, xh), (zl, zh) = cfg.x_range, cfg.z_range

    def point(raw, zero):  # (E, 2) -> (E, 2) [m]
        return torch.stack((_box(raw[:, 0], xl, xh, zero[0]), _box(raw[:, 1], zl, zh, zero[1])), -1)

    w = cfg.weight_scale * torch.tanh(a[:, 4 : 4 + 2 * m].reshape(-1, m, 2).transpose(1, 2))  # (E, 2, M)
    tau = _box(a[:, 4 + 2 * m], *cfg.tau_range)  # (E,) [s]
    return DmpParams(
        y0=point(a[:, 0:2], cfg.y0_zero), g=point(a[:, 2:4], cfg.g_zero), w=w.contiguous(), tau=tau
    )


def min_jerk(
    p0: torch.Tensor, p1: torch.Tensor, n: int, duration: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Minimum-jerk path p0 -> p1 (E, D) over n frames -> positions, velocities (E, n + 1, D).

    Quintic smoothstep 10u^3 - 15u^4 + 6u^5: zero velocity and acceleration at both ends.
    """
    u = torch.linspace(0.0, 1.0, n + 1, device=p0.device, dtype=p0.dtype)[None, :, None]  # (1, n+1, 1)
    s = u**3 * (10 - 15 * u + 6 * u**2)
    ds = 30 * u**2 * (1 - u) ** 2 / duration  # [1/s]
    d = (p1 - p0)[:, None, :]  # (E, 1, D)
    return p0[:, None, :] + d * s, d * ds


def soft_floor(
    z: torch.Tensor, vz: torch.Tensor, lo: float, width: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """C1 floor: identity above lo + width, lo + width * exp((z - lo - width) / width) below.

    Keeps z > lo for any overshoot while leaving velocity continuous (chain rule on vz).
    """
    knee = lo + width
    below = z < knee
    e = torch.exp(((z - knee) / width).clamp_max(0.0))
    return torch.where(below, lo + width * e, z), torch.where(below, vz * e, vz)


def n_frames(duration: float, frame_dt: float, name: str) -> int:
    """Frames in duration [s]; it must be a whole number of frames (within 1e-6)."""
    n = round(duration / frame_dt)
    if n < 1 or abs(n * frame_dt - duration) > 1e-6 * max(1.0, duration):
        raise ConfigError(
            f"{name} = {duration!r} s must be a positive whole number of frames of {frame_dt!r} s"
        )
    return n


def placement_trajectory(
    a: torch.Tensor, start_xz: torch.Tensor, cfg: DmpCfg, episode_s: float, frame_dt: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Action a (E, 55) -> absolute-frame x-z positions and velocities (E, T + 1, 2), world [m], [m/s].

    Frames 0..A: minimum-jerk move from start_xz (E, 2) to y0 (A = approach_s / frame_dt); frames
    A..T: the DMP from rest at y0, integrated past tau so it converges to and holds at g. Then z passes
    the soft floor at dmp.z_range[0] (a large-weight DMP can overshoot downwards). T = episode_s / frame_dt.
    """
    if start_xz.ndim != 2 or start_xz.shape != (a.shape[0], 2):
        raise ValueError(f"start_xz must be (E, 2) = ({a.shape[0]}, 2); got {tuple(start_xz.shape)}")
    t_total = n_frames(episode_s, frame_dt, "env.episode_s")
    n_app = n_frames(cfg.approach_s, frame_dt, "dmp.approach_s")
    if cfg.approach_s + cfg.tau_range[1] > episode_s + 1e-9:
        raise ConfigError(
            f"dmp.tau_range[1] = {cfg.tau_range[1]} s plus dmp.approach_s = {cfg.approach_s} s "
            f"exceeds env.episode_s = {episode_s} s"
        )
    p = decode_action(a, cfg)
    app_x, app_v = min_jerk(start_xz, p.y0, n_app, cfg.approach_s)  # (E, A+1, 2)
    dmp_x, dmp_v = rollout(p.y0, p.g, p.w, p.tau, frame_dt, t_total - n_app, cfg)  # (E, T-A+1, 2)
    xz = torch.cat((app_x[:, :-1], dmp_x), 1)  # (E, T+1, 2) [m]
    vel = torch.cat((app_v[:, :-1], dmp_v), 1)  # (E, T+1, 2) [m/s]
    z, vz = soft_floor(xz[..., 1], vel[..., 1], cfg.z_range[0], cfg.z_floor_softness)
    return torch.stack((xz[..., 0], z), -1), torch.stack((vel[..., 0], vz), -1)

"""Batched planar DMP: closed form, goal, batching, movement_primitives reference, action map."""

import dataclasses
import math

import numpy as np
import pytest
import torch

from clothfling.config import ConfigError, DmpCfg
from clothfling.motion.dmp import (
    action_dim,
    basis_centres_widths,
    decode_action,
    integrate,
    placement_trajectory,
    rollout,
)

CFG = DmpCfg()
DT = 1.0 / 120.0


def _random_params(e, seed=0, scale=100.0):
    gen = torch.Generator().manual_seed(seed)
    y0 = torch.rand(e, 2, generator=gen, dtype=torch.float64)  # (E, 2) [m]
    g = torch.rand(e, 2, generator=gen, dtype=torch.float64)  # (E, 2) [m]
    w = scale * torch.randn(e, 2, CFG.n_weights, generator=gen, dtype=torch.float64)  # (E, 2, M)
    tau = 0.6 + 1.9 * torch.rand(e, generator=gen, dtype=torch.float64)  # (E,) [s]
    return y0, g, w, tau


def test_zero_weights_is_critically_damped_spring():
    y0, g, w, tau = _random_params(5)
    y = integrate(y0, g, torch.zeros_like(w), tau, DT, 240)  # (E, 241, 2)
    t = torch.arange(241, dtype=torch.float64) * DT  # (T,)
    omega = (CFG.alpha_z / 2 / tau)[:, None, None]  # (E, 1, 1) [1/s]; beta_z = alpha_z / 4
    tt = t[None, :, None]
    exact = g[:, None] + (y0 - g)[:, None] * (1 + omega * tt) * torch.exp(-omega * tt)
    assert torch.allclose(y, exact, atol=1e-8)


def test_goal_reached_and_held():
    y0, g, w, tau = _random_params(16)
    y, v = rollout(y0, g, w, tau, DT, 600)  # 5 s >= 2 tau_max
    assert torch.allclose(y[:, -1], g, atol=1e-4)
    assert v[:, -1].abs().max() < 1e-3
    assert torch.allclose(y[:, 0], y0) and torch.all(v[:, 0] == 0)


def test_batched_equals_per_env_loop():
    y0, g, w, tau = _random_params(6)
    batched = integrate(y0, g, w, tau, DT, 200)
    for e in range(6):
        one = integrate(y0[e : e + 1], g[e : e + 1], w[e : e + 1], tau[e : e + 1], DT, 200)
        assert torch.allclose(batched[e : e + 1], one, atol=1e-12)


def test_velocity_is_derivative_of_position():
    y0, g, w, tau = _random_params(4)
    _, v = rollout(y0, g, w, tau, DT, 300)  # (E, 301, 2)
    y_fine = integrate(y0, g, w, tau, DT / 8, 8 * 300)  # (E, 2401, 2): central differences at DT / 8
    central = (y_fine[:, 9::8] - y_fine[:, 7:-2:8]) / (2 * DT / 8)  # (E, 299, 2) at frames 1..299
    scale = v.abs().amax((1, 2), keepdim=True)
    # central-difference error ~ h^2 |y'''| / 6: 0.55 % of the peak speed at h = DT, /64 at DT / 8
    assert ((central - v[:, 1:-1]).abs() / scale).max() < 5e-4


def _large_draws(n, seed):
    """Large draws: w ~ N(0, 100^2) (paper scaling), tau in [1.1, 2.75] s, y0 and g in the unit square."""
    gen = torch.Generator().manual_seed(seed)
    y0 = torch.rand(n, 2, generator=gen, dtype=torch.float64)  # (E, 2) [m]
    g = torch.rand(n, 2, generator=gen, dtype=torch.float64)  # (E, 2) [m]
    w = 100.0 * torch.randn(n, 2, CFG.n_weights, generator=gen, dtype=torch.float64)  # (E, 2, M)
    tau = 1.1 + 1.65 * torch.rand(n, generator=gen, dtype=torch.float64)  # (E,) [s]
    return y0, g, w, tau


def _reference(y0, g, w, tau_s, exact_stages):
    """movement_primitives' RK4 trajectory (T, 2) at 120 Hz for our Eq. 5 parameters (weights w (g - y0)).

    Its ``dmp_step_rk4(last_t, t, ...)`` takes the phase at (t, t + dt/2, t + dt), one output step ahead
    of the state at last_t. ``exact_stages`` moves its phase clock back one step (start_t = dt,
    goal_t = tau + dt, so x(t) = exp(-alpha_x (t - dt) / tau)): stages at (last_t, last_t + dt/2, t).
    """
    dmp_mod = pytest.importorskip("movement_primitives.dmp")
    ref = dmp_mod.DMP(n_dims=2, execution_time=tau_s, dt=DT, n_weights_per_dim=CFG.n_weights)
    ref.configure(start_y=y0.numpy(), goal_y=g.numpy())
    ref.set_weights((w * (g - y0)[:, None]).numpy().ravel())
    if exact_stages:
        ref.forcing_term.start_t, ref.forcing_term.goal_t = DT, tau_s + DT
    t, y = ref.open_loop(step_function="rk4")
    return t, y


def _rel_err(ours, ref):
    """Largest |ours - ref| over the common samples, per axis as a fraction of ref's range -> max."""
    m = min(len(ours), len(ref))  # its arange(0, tau + dt, dt) holds one sample more in about half the draws
    return float((np.abs(ours[:m] - ref[:m]).max(0) / np.ptp(ref[:m], axis=0)).max())


def test_basis_matches_movement_primitives():
    """Same RBF centres (evenly spaced in time) and widths (overlap 0.8) as the reference, to rounding."""
    dmp_mod = pytest.importorskip("movement_primitives.dmp")
    c, h = basis_centres_widths(CFG, dtype=torch.float64)  # (M,), (M,)
    for tau_s in (1.1, 2.75):
        ft = dmp_mod.DMP(n_dims=2, execution_time=tau_s, dt=DT, n_weights_per_dim=CFG.n_weights).forcing_term
        assert ft.alpha_z == pytest.approx(CFG.alpha_x, rel=1e-15)
        np.testing.assert_allclose(ft.centers, c.numpy(), rtol=1e-13, atol=0)
        np.testing.assert_allclose(ft.widths, h.numpy(), rtol=1e-13, atol=0)


@pytest.mark.parametrize("seed", [0, 1])
def test_matches_movement_primitives_at_its_stage_times(seed):
    """With the reference's phase clock at the textbook stage times the two DMPs are the same integrator.

    Measured on 200 such draws: one RK4 step per frame agrees to 5e-15 of the range (same RBFs, same
    classical RK4 on (y, v), same t = k dt); our default two substeps per frame to 1.5e-6.
    """
    y0, g, w, tau = _large_draws(3, seed)
    one_step = dataclasses.replace(CFG, integration_substeps=1)
    for e in range(3):
        tau_s = float(tau[e])
        t_ref, y_ref = _reference(y0[e], g[e], w[e], tau_s, exact_stages=True)
        n = len(t_ref) - 1
        np.testing.assert_allclose(t_ref, np.arange(n + 1) * DT, rtol=0, atol=1e-12)
        args = (y0[e : e + 1], g[e : e + 1], w[e : e + 1], tau[e : e + 1], DT, n)
        assert _rel_err(integrate(*args, one_step)[0].numpy(), y_ref) < 1e-10
        assert _rel_err(integrate(*args)[0].numpy(), y_ref) < 1e-5  # the issue asked for 0.3 %


def test_movement_primitives_phase_lead_is_the_whole_difference():
    """Ours against the reference as shipped differs by its phase lead alone (0.93 % median, 2.7 % max)."""
    y0, g, w, tau = _large_draws(3, 7)
    for e in range(3):
        tau_s = float(tau[e])
        _, y_lead = _reference(y0[e], g[e], w[e], tau_s, exact_stages=False)
        _, y_exact = _reference(y0[e], g[e], w[e], tau_s, exact_stages=True)
        ours = integrate(y0[e : e + 1], g[e : e + 1], w[e : e + 1], tau[e : e + 1], DT, len(y_lead) - 1)
        lead = _rel_err(y_exact, y_lead)  # what the one-step lead does to the reference itself
        assert 1e-3 < lead < 0.05
        assert abs(_rel_err(ours[0].numpy(), y_lead) - lead) < 1e-5


def test_decode_zero_action_is_the_default_motion():
    p = decode_action(torch.zeros(3, action_dim(CFG)), CFG)
    assert torch.allclose(p.y0, torch.tensor(CFG.y0_zero).expand(3, 2))
    assert torch.allclose(p.g, torch.tensor(CFG.g_zero).expand(3, 2))
    assert torch.all(p.w == 0) and p.w.shape == (3, 2, CFG.n_weights)
    assert torch.allclose(p.tau, torch.full((3,), sum(CFG.tau_range) / 2))


def test_decode_bounds_and_layout():
    a = 1e6 * torch.randn(200, action_dim(CFG), dtype=torch.float64)
    p = decode_action(a, CFG)
    for pt in (p.y0, p.g):
        assert pt[:, 0].min() >= CFG.x_range[0] and pt[:, 0].max() <= CFG.x_range[1]
        assert pt[:, 1].min() >= CFG.z_range[0] and pt[:, 1].max() <= CFG.z_range[1]
    assert p.w.abs().max() <= CFG.weight_scale
    assert p.tau.min() >= CFG.tau_range[0] and p.tau.max() <= CFG.tau_range[1]
    b = torch.zeros(1, action_dim(CFG))
    b[0, 4 + 2 * 3 + 1] = 1.0  # kernel 4, z axis
    q = decode_action(b, CFG)
    assert (
        q.w[0, 1, 3] == pytest.approx(CFG.weight_scale * math.tanh(1.0)) and q.w.abs().sum() == q.w[0, 1, 3]
    )


def test_nan_action_names_index():
    a = torch.zeros(2, action_dim(CFG))
    a[1, 54] = float("nan")
    with pytest.raises(ValueError, match=r"action\[1, 54\] \(tau\)"):
        decode_action(a, CFG)
    a[1, 54] = 0.0
    a[0, 7] = float("inf")
    with pytest.raises(ValueError, match=r"action\[0, 7\] \(w_2_z\)"):
        decode_action(a, CFG)
    with pytest.raises(ValueError, match="action must be"):
        decode_action(torch.zeros(2, 54), CFG)


def test_placement_trajectory_shape_ends_and_floor():
    e = 32
    a = 3.0 * torch.randn(e, action_dim(CFG), dtype=torch.float64)
    start = torch.tensor([[0.0, 0.85]], dtype=torch.float64).expand(e, 2)
    xz, vel = placement_trajectory(a, start, CFG, 3.0, DT)
    assert xz.shape == (e, 361, 2) and vel.shape == (e, 361, 2)
    assert torch.allclose(xz[:, 0], start) and torch.all(vel[:, 0] == 0)
    p = decode_action(a, CFG)
    n_app = round(CFG.approach_s / DT)
    assert torch.allclose(xz[:, n_app, 0], p.y0[:, 0])
    assert xz[..., 1].min() > CFG.z_range[0]
    # continuity: no frame-to-frame jump larger than the velocity allows
    step = (xz[:, 1:] - xz[:, :-1]).abs()
    vmax = torch.maximum(vel[:, 1:].abs(), vel[:, :-1].abs())
    assert torch.all(step <= vmax * DT * 1.5 + 1e-9)
    zero = placement_trajectory(torch.zeros(1, 55, dtype=torch.float64), start[:1], CFG, 3.0, DT)[0]
    # the zero action: approach to y0_zero, then the zero-weight DMP ends (and holds) at g_zero
    assert torch.allclose(zero[0, n_app], torch.tensor(CFG.y0_zero, dtype=torch.float64))
    assert torch.allclose(zero[0, -1], torch.tensor(CFG.g_zero, dtype=torch.float64), atol=1e-3)


def test_placement_rejects_overlong_tau():
    cfg = DmpCfg(tau_range=(0.6, 2.8))
    with pytest.raises(ConfigError, match="tau_range"):
        placement_trajectory(torch.zeros(1, 55), torch.zeros(1, 2), cfg, 3.0, DT)

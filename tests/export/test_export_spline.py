"""The export's bounded quintic: 1 kHz joint derivatives within the 120 Hz samples' finite differences.

The env checks |Delta^m q| / h^m at 120 Hz (robot.feasibility); the interpolating quintic that the export
used before overshoots those at an acceleration step, so placements the env passed broke the Panda's
acceleration limit at 1 kHz (15 of 20 cloths of a ci policy, up to 1.04x). These tests pin the bound, the
error it costs at the samples, and the step, with the interpolating quintic beside it to show the test
can fail.
"""

import numpy as np
import pytest
import torch

from clothfling.config import EnvCfg
from clothfling.export import trajectory
from clothfling.export.spline import resample, with_rest
from clothfling.export.trajectory import PREFILTERS, TCP_TOL, export_episode, fit, scene_for
from clothfling.robot import panda

torch.set_num_threads(1)
DT = 1.0 / 120.0
SCENE = scene_for(EnvCfg())
READY = np.array(panda.Q_READY * 2)  # (14,) [rad] both arms at Franka's ready pose
PANDA_QDD = panda.limits(model="panda").qdd_max.numpy()  # (7,) [rad/s^2]


def _random_walk(seed: int) -> np.ndarray:
    """(260, 14) rough samples: a random walk of velocity (jittery acceleration), 30 held at each end."""
    rng = np.random.default_rng(seed)
    vel = 0.5 * np.cumsum(rng.standard_normal((200, 14)), 0)  # (200, 14) [rad/s]
    return with_rest(READY + np.cumsum(vel, 0) * DT, 30, 30)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_derivatives_stay_within_the_samples_differences(seed):
    """max |q^(m)| at 1 kHz <= max |Delta^m q| / h^m of the samples, m = 0..4 (B-splines: convex weights).

    m = 0 as the range of each joint. 1e-9 relative covers rounding. The interpolating quintic breaks
    the m = 2 bound on the same samples (by > 10 % here), so the test can fail.
    """
    q = _random_walk(seed)
    tr = resample(q, DT)
    lo, hi = q.min(0), q.max(0)
    assert np.all(tr.q >= lo - 1e-12) and np.all(tr.q <= hi + 1e-12)
    for m, d in enumerate((tr.dq, tr.ddq, tr.jerk, tr.spline(tr.t, 4)), start=1):
        bound = np.abs(np.diff(tr.knot_q, m, axis=0)).max(0) / DT**m  # (14,)
        assert np.all(np.abs(d).max(0) <= bound * (1 + 1e-9)), m
    interp = resample(q, DT, beta=None)
    fd2 = np.abs(np.diff(interp.knot_q, 2, axis=0)).max(0) / DT**2  # (14,)
    assert np.abs(interp.ddq).max(0).max() > 1.1 * fd2.max()


def test_error_at_the_samples_is_a_quarter_h_squared_acceleration():
    """At sample j the bounded spline is q_j + h^2 (a_{j-1} + 28 a_j + a_{j+1}) / 120 (a = Delta^2 q / h^2),
    so |error| <= h^2 max |a| / 4 per joint; on a smooth motion the prefilter beta = 1 cancels most of it."""
    q = _random_walk(3)
    tr = resample(q, DT)
    a = np.zeros_like(tr.knot_q)
    a[1:-1] = np.diff(tr.knot_q, 2, axis=0) / DT**2  # (K, 14) [rad/s^2]
    err = tr.spline(tr.knot_t) - tr.knot_q  # (K, 14) [rad]
    expect = DT**2 * (a[:-2] + 28 * a[1:-1] + a[2:]) / 120  # samples 1..K-2
    np.testing.assert_allclose(err[1:-1], expect, atol=1e-14)
    assert np.all(np.abs(err).max(0) <= DT**2 * np.abs(a).max(0) / 4 + 1e-15)
    t = np.arange(241)[:, None] * DT
    smooth = with_rest(READY + 0.3 * (1 - np.cos(2 * np.pi * t)) ** 2, 30, 30)  # 1 Hz, 1.2 rad, C2 at rest

    def at_samples(beta):
        tr = resample(smooth, DT, beta=beta)
        return np.abs(tr.spline(tr.knot_t) - tr.knot_q).max()

    a_max = np.abs(np.diff(smooth, 2, axis=0)).max() / DT**2  # 47 rad/s^2
    assert 0.5 * DT**2 * a_max / 4 < at_samples(0.0) <= DT**2 * a_max / 4
    assert at_samples(1.0) < 0.05 * at_samples(0.0)


def _accel_step(ratio: float, offset: float, seconds: float = 0.15) -> np.ndarray:
    """(K, 14) samples: arm 1 joint 4 accelerates from rest at ``ratio`` x the Panda limit for ``seconds``,
    decelerates as long, then holds; the step starts ``offset`` sample periods after a sample."""
    a = ratio * PANDA_QDD[3]  # [rad/s^2]
    t = np.arange(round((2 * seconds + 0.1) / DT) + 1) * DT - offset * DT
    u = np.clip(t, 0.0, None)
    w = np.clip(u - seconds, 0.0, seconds)
    x = np.where(u < seconds, a * u**2 / 2, a * seconds**2 / 2 + a * seconds * w - a * w**2 / 2)  # [rad]
    q = np.repeat(READY[None], len(t), 0)
    q[:, 3] += x
    return with_rest(q, 30, 30)


@pytest.mark.parametrize("offset", [0.0, 0.3, 0.7])
def test_acceleration_step_near_the_limit_passes_at_1khz(offset):
    """The DMP-start case: an acceleration step to 0.97x the Panda limit on arm 1 joint 4. The env's
    120 Hz check passes it; the exported 1 kHz trajectory passes every Panda limit, within 0.5 mm at the
    TCP. The interpolating quintic through the same samples overshoots the step to 1.14-1.24x and breaks
    the limit (the export before this spline), so the test can fail."""
    q = _accel_step(0.97, offset)
    fd = np.abs(np.diff(q, 2, axis=0)).max(0)[3] / DT**2 / PANDA_QDD[3]
    assert 0.9 < fd <= 0.97 + 1e-9  # what the env sees: near the limit, within it
    ex = export_episode(q, DT, SCENE)
    assert ex.traj.prefilter == 0.0 and ex.knot_tcp_error < TCP_TOL and ex.between_tcp_dev < TCP_TOL
    use = ex.use["panda"]
    assert all(float(w.ratio[0]) <= 1.0 for w in use.values())
    assert float(use["qdd"].ratio[0]) <= fd + 1e-9 and int(use["qdd"].joint[0]) == 3
    before = export_episode(q, DT, SCENE, prefilters=(None,))
    qdd = before.use["panda"]["qdd"]
    assert float(qdd.ratio[0]) > 1.1 and (int(qdd.arm[0]), int(qdd.joint[0])) == (0, 3)


def test_fit_takes_the_first_prefilter_within_the_tcp_tolerance(monkeypatch):
    """The bounded spline (beta 0) unless its TCP error is over TCP_TOL; then the next, down to exact."""
    q = _accel_step(0.97, 0.3)
    errs = {b: fit(q, DT, SCENE, prefilters=(b,))[1] for b in PREFILTERS}
    assert errs[None] < 1e-12 and errs[0.0] > errs[1.0] and errs[0.0] < TCP_TOL
    assert fit(q, DT, SCENE)[0].prefilter == 0.0
    tol = (errs[0.5] + errs[0.25]) / 2  # beta 0.25 just misses it, 0.5 meets it
    monkeypatch.setattr(trajectory, "TCP_TOL", tol)
    traj, err, _ = fit(q, DT, SCENE)
    assert traj.prefilter == 0.5 and err <= tol
    monkeypatch.setattr(trajectory, "TCP_TOL", 1e-12)
    assert fit(q, DT, SCENE)[0].prefilter is None

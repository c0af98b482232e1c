"""120 Hz joint samples -> a 1 kHz robot trajectory: rest segments, a quintic B-spline, its derivatives.

Why the samples are the spline's control points and not its interpolation points: the env's limit
check (``robot.feasibility``) bounds the samples' finite differences |Delta^m q| / h^m at 120 Hz. A
uniform quintic B-spline with coefficients c has the m-th derivative sum_i (Delta^m c)_i / h^m B_i,
a convex combination (B-splines are >= 0 and sum to 1), so with c = the samples every joint's 1 kHz
position, velocity, acceleration and jerk stay within the range of the env's 120 Hz ones: a placement
the env passes passes at 1 kHz. The interpolating quintic (scipy ``make_interp_spline``, k = 5, the
export before) has no such bound: through the acceleration step where the DMP starts, it peaks 1.047x
the samples' largest second difference (median of 20 ci-policy cloths; 1.04x the Panda limit where
the env saw 0.995x), and 1.14-1.24x on a clean step (tests/export/test_export_spline.py).

The price is that the spline passes near, not through, the samples (Schoenberg's variation-
diminishing approximation): at sample j it is (q_{j-2} + 26 q_{j-1} + 66 q_j + 26 q_{j+1} + q_{j+2}) /
120, i.e. q_j + h^2 (a_{j-1} + 28 a_j + a_{j+1}) / 120 with a the samples' second differences / h^2,
at most 0.25 h^2 max|a| per joint (1.7e-4 rad at 10 rad/s^2). ``prefilter`` beta in (0, 1] takes
beta / 4 of the second difference off the control points (c = q - beta Delta^2 q / 4), which cancels
that much of the error at the price of the bound; ``beta=None`` is the exact interpolating quintic.
``export.trajectory`` takes the smallest beta whose TCP error meets the 0.5 mm the export promises.

The motion's timing is kept (knot j at j h), the spline is C4 (the jerk libfranka limits is
continuous), and the first and last sample held for ``REST_S`` make it start and end exactly at rest
(q' = q'' = 0 there; the spline is constant over each rest but its last 3 sample periods next to the
motion, where the B-splines of the moving samples reach in). Rest segments are added before and after
instead of slowing the motion. libfranka's 1 kHz loop needs the first and last
command on the 1 ms grid: the end rest grows by up to two 120 Hz samples so that the last knot falls on it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import BSpline, make_interp_spline

REST_S = 0.25
"""Rest added before and after the motion (and between probing and placement) [s]."""
EXPORT_HZ = 1000
"""libfranka's control rate [Hz]."""
DEGREE = 5
"""Quintic: C4, so jerk is continuous and its derivative (libfranka does not limit it) bounded."""
_MAX_PAD = 1000


@dataclass
class Resampled:
    """A trajectory on the 1 kHz grid (T samples) with the spline's analytic derivatives."""

    t: np.ndarray  # (T,) [s] from the first command
    q: np.ndarray  # (T, 14) [rad] arm 1 then arm 2
    dq: np.ndarray  # (T, 14) [rad/s]
    ddq: np.ndarray  # (T, 14) [rad/s^2]
    jerk: np.ndarray  # (T, 14) [rad/s^3]
    knot_t: np.ndarray  # (K,) [s] time of each 120 Hz sample (rest samples included)
    knot_q: np.ndarray  # (K, 14) [rad] the samples the spline follows (exactly where beta is None)
    spline: BSpline
    prefilter: float | None  # beta of ``control_points``; None: the interpolating quintic


def rest_frames(seconds: float, knot_dt: float) -> int:
    """Number of held samples that make a rest of ``seconds`` at the sample period ``knot_dt``."""
    return max(1, math.ceil(seconds / knot_dt - 1e-9))


def with_rest(q: np.ndarray, before: int, after: int) -> np.ndarray:
    """q (K, D) with its first sample repeated ``before`` and its last ``after`` times -> (K', D)."""
    return np.concatenate([np.repeat(q[:1], before, 0), q, np.repeat(q[-1:], after, 0)])


def _end_padding(k: int, knot_dt: float, hz: float) -> int:
    """Extra held samples so that (k + pad - 1) knot_dt is a whole number of 1/hz periods."""
    for pad in range(_MAX_PAD):
        steps = (k + pad - 1) * knot_dt * hz
        if abs(steps - round(steps)) < 1e-6:
            return pad
    raise ValueError(f"the sample period {knot_dt} s never lands on the {hz} Hz grid")


def control_points(q: np.ndarray, beta: float = 0.0) -> np.ndarray:
    """(K + 6, D) coefficients of the uniform quintic for samples q (K, D): the samples, each end held
    for 3 more (the B-splines centred on them reach 3 knots out), less beta / 4 of the second difference."""
    c = with_rest(q, 3, 3)  # (K + 6, D)
    if beta:
        d2 = np.zeros_like(c)
        d2[1:-1] = c[2:] - 2 * c[1:-1] + c[:-2]
        c = c - beta / 4 * d2
    return c


def bounded_spline(q: np.ndarray, knot_dt: float, beta: float = 0.0) -> BSpline:
    """Uniform quintic B-spline with ``control_points(q, beta)``, the one of coefficient j centred on
    sample j's time j knot_dt; defined on [-knot_dt, K knot_dt] (the samples' span and one beyond)."""
    c = control_points(q, beta)
    knots = (np.arange(len(c) + DEGREE + 1) - (DEGREE + 1)) * knot_dt  # B_i spans knots i .. i + 6
    return BSpline(knots, c, DEGREE, axis=0)


def interpolating_spline(q: np.ndarray, knot_dt: float) -> BSpline:
    """The quintic through every sample q (K, D) at its time, q' = q'' = 0 at both ends."""
    knot_t = np.arange(len(q)) * knot_dt
    rest = [(1, np.zeros(q.shape[1])), (2, np.zeros(q.shape[1]))]
    return make_interp_spline(knot_t, q, k=DEGREE, bc_type=(rest, rest), axis=0)


def resample(q: np.ndarray, knot_dt: float, hz: float = EXPORT_HZ, beta: float | None = 0.0) -> Resampled:
    """The quintic of q (K, D) sampled every ``knot_dt`` [s], on the hz grid (module docstring).

    q must already hold its rest segments (``with_rest``; >= 4 equal samples at each end give q' = q'' = 0
    there for every beta). beta: ``control_points``' prefilter in [0, 1], None to interpolate.
    """
    if q.ndim != 2 or q.shape[0] < 4:
        raise ValueError(f"q must be (K >= 4, D) samples; got {q.shape}")
    if beta is not None and not 0.0 <= beta <= 1.0:
        raise ValueError(f"beta = {beta!r} is not allowed; allowed 0 to 1, or None (interpolate)")
    q = with_rest(q.astype(np.float64), 0, _end_padding(len(q), knot_dt, hz))  # (K', D)
    knot_t = np.arange(len(q)) * knot_dt  # (K',) [s]
    spline = interpolating_spline(q, knot_dt) if beta is None else bounded_spline(q, knot_dt, beta)
    n = round(knot_t[-1] * hz)
    t = np.arange(n + 1) / hz  # (T,) [s]
    t[-1] = knot_t[-1]  # exactly the last knot (equal up to rounding)
    d = [spline(t, nu) for nu in range(4)]  # 4 x (T, D)
    return Resampled(t, *d, knot_t=knot_t, knot_q=q, spline=spline, prefilter=beta)


__all__ = [
    "DEGREE",
    "EXPORT_HZ",
    "REST_S",
    "Resampled",
    "bounded_spline",
    "control_points",
    "interpolating_spline",
    "resample",
    "rest_frames",
    "with_rest",
]

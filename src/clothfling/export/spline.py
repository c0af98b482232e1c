"""120 Hz joint samples -> a 1 kHz robot trajectory: rest segments, a quintic spline, its derivatives.

Why a quintic interpolating spline (scipy ``make_interp_spline``, k = 5): it passes exactly through every
IK sample at its own time (the motion's timing is kept, nothing is re-timed), it is C4 so the jerk that
libfranka limits is continuous, and its end conditions q' = q'' = 0 make the command start and end at
rest. Rest segments (the first and last sample held for ``REST_S``) are added before and after instead
of slowing the motion, so the path between them is the one the simulator ran. libfranka's 1 kHz loop
needs the first and last command on the 1 ms grid: the end rest grows by up to two 120 Hz samples so
that the last knot falls on it.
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
    knot_q: np.ndarray  # (K, 14) [rad] the samples the spline passes through
    spline: BSpline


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


def resample(q: np.ndarray, knot_dt: float, hz: float = EXPORT_HZ) -> Resampled:
    """Quintic spline through q (K, D) sampled every ``knot_dt`` [s], at rest at both ends, on the hz grid.

    q must already hold its rest segments (``with_rest``); both ends get q' = q'' = 0.
    """
    if q.ndim != 2 or q.shape[0] < 4:
        raise ValueError(f"q must be (K >= 4, D) samples; got {q.shape}")
    q = with_rest(q.astype(np.float64), 0, _end_padding(len(q), knot_dt, hz))  # (K', D)
    knot_t = np.arange(len(q)) * knot_dt  # (K',) [s]
    rest = [(1, np.zeros(q.shape[1])), (2, np.zeros(q.shape[1]))]
    spline = make_interp_spline(knot_t, q, k=5, bc_type=(rest, rest), axis=0)
    n = round(knot_t[-1] * hz)
    t = np.arange(n + 1) / hz  # (T,) [s]
    t[-1] = knot_t[-1]  # exactly the last knot (equal up to rounding)
    d = [spline(t, nu) for nu in range(4)]  # 4 x (T, D)
    return Resampled(t, *d, knot_t=knot_t, knot_q=q, spline=spline)


__all__ = ["EXPORT_HZ", "REST_S", "Resampled", "resample", "rest_frames", "with_rest"]

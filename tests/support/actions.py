"""Raw policy actions built from the DMP they should decode to, for tests that need a known placement."""

import math

import torch

from clothfling.config import DmpCfg


def _raw(value: float, lo: float, hi: float, zero: float | None = None) -> float:
    """The raw action entry that ``motion.dmp._box`` maps to ``value`` in [lo, hi] (inverse sigmoid)."""
    u0 = 0.5 if zero is None else (zero - lo) / (hi - lo)
    u = (value - lo) / (hi - lo)
    return math.log(u / (1 - u)) - math.log(u0 / (1 - u0))


def dmp_action(y0: tuple[float, float], g: tuple[float, float], tau: float) -> torch.Tensor:
    """(55,) raw action of a straight DMP (zero weights) from y0 to g [m] (world x, z) over tau [s]."""
    d = DmpCfg()
    a = torch.zeros(55)
    a[0], a[1] = _raw(y0[0], *d.x_range, d.y0_zero[0]), _raw(y0[1], *d.z_range, d.y0_zero[1])
    a[2], a[3] = _raw(g[0], *d.x_range, d.g_zero[0]), _raw(g[1], *d.z_range, d.g_zero[1])
    a[54] = _raw(tau, *d.tau_range)
    return a

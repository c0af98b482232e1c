"""Which XPBD solver sweeps can be skipped (the shortcuts) for every cloth a config can make: shared by
every XPBD path (Warp env-thread, block, numba), which all run the same sweeps."""

from __future__ import annotations

import torch

from clothfling.config import ClothCfg, SimCfg
from clothfling.sim.formulas import alpha_tilde, rows_for_length
from clothfling.sim.materials import EnvMaterials

NEAR_RIGID = 1.0e-3
"""alpha-tilde / (w_i + w_j) below which a constraint keeps no multiplier: its compliant equilibrium
offset alpha-tilde * lambda is then < 0.1 % of any residual the sweep corrects (cotton's 1e-6 m/N
stretch at 16 substeps: 4.5e-4 at the heaviest particle)."""
SOFT = 20.0
"""alpha-tilde / (w_i + w_j) above which a constraint is projected in a substep's first sweep only:
XPBD answers a later sweep's residual with gain (w_i + w_j) / (w_i + w_j + alpha-tilde) < 5 %, and
the first sweep already meets its own equation (cotton's 1 m/N bend at 16 substeps: >= 112)."""


def xpbd_shortcuts(a_stretch: float, a_bend, w_min, w_max) -> tuple[int, int]:
    """(bend_once, stretch_rigid) flags for alpha-tildes ``a_*`` and free inverse masses in [w_min, w_max].

    A pair's w_i + w_j lies in [w_min, 2 w_max] (one end may be held, w = 0). ``a_bend``, ``w_min`` and
    ``w_max`` may be per cloth (E,): the flags hold for all of them.
    """
    a_bend = torch.as_tensor(a_bend, dtype=torch.float64)
    w_min = torch.as_tensor(w_min, dtype=torch.float64)
    w_max = torch.as_tensor(w_max, dtype=torch.float64)
    return int(bool((a_bend >= SOFT * 2.0 * w_max).all())), int(bool((a_stretch <= NEAR_RIGID * w_min).all()))


def row_spacing_span(cloth: ClothCfg) -> tuple[float, float]:
    """(min, max) row spacing L / (rows - 1) [m] over every length in [length_min, length_max]: at the
    ends and on both sides of each rounding boundary of ``rows_for_length``."""
    lo, hi, sp = cloth.length_min, cloth.length_max, cloth.spacing
    cuts = [(k + 0.5) * sp for k in range(int(lo / sp), int(hi / sp) + 2)]
    lengths = [lo, hi] + [c + d for c in cuts for d in (-1e-9, 1e-9) if lo <= c + d <= hi]
    dy = [length / (rows_for_length(length, sp) - 1) for length in lengths]
    return min(dy), max(dy)


def span_shortcuts(cloth: ClothCfg, sim: SimCfg, span: EnvMaterials) -> tuple[int, int]:
    """(bend_once, stretch_rigid) that hold for every cloth ``cloth`` can make: any length of its range,
    any material between ``span``'s entries (lo, hi per field). Why from the config and not the batch:
    an env's physics must not depend on the other envs it runs with (lengths and materials)."""
    dt = sim.frame_dt / sim.substeps
    dx = cloth.width / (rows_for_length(cloth.width, cloth.spacing) - 1)
    dy_lo, dy_hi = row_spacing_span(cloth)
    rho = span.areal_density
    w_min = 1.0 / (float(rho.max()) * dx * dy_hi)  # the heaviest particle: interior, densest, longest rows
    w_max = 1.0 / (float(rho.min()) * dx * dy_lo / 4.0)  # the lightest: a corner
    a_bend = alpha_tilde(float(span.bend_compliance.min()), dt)
    return xpbd_shortcuts(alpha_tilde(cloth.stretch_compliance, dt), a_bend, w_min, w_max)

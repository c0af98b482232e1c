"""The named scalar record every XPBD frame kernel takes: ``FrameParams``.

Why a record: one definition of a frame's scalars for every kernel. The Warp env-thread and block
kernels take it as one struct argument (``FrameParamsWp``, made from the record's fields) and the
numba path as a named tuple, both reading fields by name (``p.dt``). A new scalar is one field here,
set in ``XpbdCloth._kernel_params``, and read by the kernels that use it.
"""

from __future__ import annotations

from typing import NamedTuple, get_type_hints

import numpy as np
import warp as wp


class FrameParams(NamedTuple):
    """Scalar arguments of one control frame of the grid-cloth XPBD (all envs of a backend)."""

    cols: int  # particles across the width
    n_max: int  # padded particle slots per env
    substeps: int
    iterations: int  # Gauss-Seidel sweeps per substep
    stretch_passes: int  # structural sweeps per iteration
    bend_once: int  # 1: bending in a substep's first sweep only (``shortcuts.xpbd_shortcuts``)
    stretch_rigid: int  # 1: no structural multiplier kept
    aero_every: int  # substeps between air-force updates
    dt: float  # [s] substep
    gravity: float  # [m/s^2] along z
    a_stretch: float  # structural alpha-tilde (``formulas.alpha_tilde``)
    k_drag: float  # [kg/m^3] 1/2 rho C_d (``ClothCfg.air_coefficients``)
    k_lift: float  # [kg/m^3] 1/2 rho C_l
    thickness: float  # [m] ground and layer contact distance
    mu_self: float  # Coulomb coefficient between layers
    max_speed: float  # [m/s] divergence guard
    max_stretch: float  # divergence guard: edge length / rest length

    def numba(self) -> FrameParams:
        """The record as numba scalars (int64, float32), the types the CPU kernels compile for."""
        cast = [np.int64 if t is int else np.float32 for t in _TYPES.values()]
        return FrameParams(*(c(v) for c, v in zip(cast, self, strict=True)))

    def warp(self) -> FrameParamsWp:
        """The record as the Warp kernels' struct (int32, float32)."""
        s = FrameParamsWp()
        for name, value in zip(_TYPES, self, strict=True):
            setattr(s, name, value)
        return s


_TYPES = get_type_hints(FrameParams)  # field -> int / float, in order

FrameParamsWp = wp.struct(
    type(
        "FrameParamsWp",
        (),
        {
            "__annotations__": {k: wp.int32 if t is int else wp.float32 for k, t in _TYPES.items()},
            "__module__": __name__,
            "__qualname__": "FrameParamsWp",
            "__doc__": "``FrameParams`` as a Warp struct: one kernel argument for the whole record.",
        },
    )
)

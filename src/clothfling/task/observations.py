"""The 92-dim observation of paper Section IV-E (98 with the oracle's features, ``obs_dim``).

Index table (all world frame, SI units, no normalisation here: the policy's RSL-RL
``EmpiricalNormalization`` standardises each dimension from running statistics):

| slice      | size | content                                                               |
|------------|------|-----------------------------------------------------------------------|
| 0:14       | 14   | joint positions at the episode start, arm 1 then arm 2 [rad]          |
| 14:28      | 14   | joint velocities at the episode start, arm 1 then arm 2 [rad/s]       |
| 28:44      | 16   | absolute-frame (x, z) at the 8 probing samples, sample-major [m]      |
| 44:92      | 48   | free corners 2 and 3, (x, y, z), at the 8 probing samples [m]         |

Sample-major means ``[x_0, z_0, x_1, z_1, ...]`` and ``[c2_0 (3), c3_0 (3), c2_1 (3), ...]``.
``static-start`` zeroes 28:92 (paper Section V: "all observations are set to zero").
``EnvCfg.observation = "oracle"`` appends ``oracle_features`` at 92:98 (length [m], areal density
[kg/m^2], log10 shear and bend compliance [log10 m/N], damping [1/s], friction): never zeroed.
"""

from __future__ import annotations

import torch

OBS_DIM = 92
ORACLE_DIM = 6
JOINT_POS = slice(0, 14)
JOINT_VEL = slice(14, 28)
PROBE_ABS = slice(28, 44)
PROBE_CORNERS = slice(44, 92)
ORACLE_LAYOUT = (
    "true length [m], areal density [kg/m^2], log10 shear compliance [log10 m/N], "
    "log10 bend compliance [log10 m/N], damping [1/s], ground friction"
)
"""What ``oracle_features`` puts at 92:98, in order (the export's decode spec quotes it)."""


def obs_dim(observation: str) -> int:
    """Observation width for ``EnvCfg.observation``: 92, or 98 with the oracle's features appended."""
    return OBS_DIM + (ORACLE_DIM if observation == "oracle" else 0)


def build_observation(
    q: torch.Tensor,  # (E, 14) [rad]
    qd: torch.Tensor,  # (E, 14) [rad/s]
    probe_abs_xz: torch.Tensor,  # (E, S, 2) [m] world
    probe_free_corners_w: torch.Tensor,  # (E, S, 2, 3) [m] world
    *,
    zero_probe: bool,
) -> torch.Tensor:
    """Concatenate the four parts into (E, 92); ``zero_probe`` gives the static-start baseline."""
    e = q.shape[0]
    probe = torch.cat([probe_abs_xz.reshape(e, -1), probe_free_corners_w.reshape(e, -1)], dim=1)
    if probe.shape[1] != OBS_DIM - 28:
        raise ValueError(f"probing part has {probe.shape[1]} dims; the paper's layout needs {OBS_DIM - 28}")
    if zero_probe:
        probe = torch.zeros_like(probe)
    return torch.cat([q, qd, probe], dim=1).to(torch.float32)


def oracle_features(lengths: torch.Tensor, materials) -> torch.Tensor:
    """(E, 6) float32: the true length (E,) [m] and material (``sim.materials.EnvMaterials``) per env."""
    m = materials
    cols = [lengths.cpu().double(), m.areal_density, m.shear_compliance.log10(), m.bend_compliance.log10()]
    return torch.stack([*cols, m.damping, m.friction], 1).to(torch.float32)

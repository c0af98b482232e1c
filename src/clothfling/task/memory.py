"""How much memory a FlingEnv will take, checked against what the machine has before anything is made.

``--envs 1000000`` would otherwise pass the range check and meet the kernel's OOM killer. The estimate
is per env: the cloth's particles (state, solver scratch, contact hash: ``PARTICLE_BYTES`` each), its
contact pair slots (``sim`` ``self_contact_pairs`` per particle, ``PAIR_BYTES`` each) and the
episode's frames (probe, placement at up to ``SLOWDOWN`` x its time, settle: ``FRAME_BYTES`` each,
the motion plan, IK tracking and recorded rows). ``FRAME_BYTES`` is calibrated on one measurement:
the resident memory of ``quick`` FlingEnvs grew by 565 kB per env from 16 to 128 envs after one step
(2026-12-22, numba CPU path, zero actions, 780 frames); the particle and pair sizes are counted from
the arrays. With the episode allowed ``SLOWDOWN`` x its time the estimate (918 kB per env at
``quick``) is an upper one: 1.6x what the measured, unslowed batch held.
"""

from __future__ import annotations

import math
from pathlib import Path

from clothfling.config import ConfigError, EnvCfg
from clothfling.sim.formulas import rows_for_length

PARTICLE_BYTES = 256
"""Per particle: position, velocity, previous position, force (4 x 12), inverse mass, multipliers,
contact groups and centres, and the numba path's lane scratch."""
PAIR_BYTES = 20
"""Per contact pair slot: particle index, triangle (3 indices), side."""
FRAME_BYTES = 490
"""Per env and frame of the episode (calibrated, see the module doc)."""
SLOWDOWN = 3.0
"""Time-scaling the estimate allows when ``env.max_time_scale`` sets no cap."""


def bytes_per_env(cfg: EnvCfg) -> int:
    """Estimated bytes one env of ``cfg`` holds."""
    cloth, sim = cfg.cloth, cfg.sim
    particles = rows_for_length(cloth.width, cloth.spacing) * rows_for_length(cloth.length_max, cloth.spacing)
    slow = cfg.max_time_scale or SLOWDOWN
    frames = math.ceil((cfg.probe.duration + cfg.episode_s * slow + cfg.settle_s) / sim.frame_dt)
    return particles * (PARTICLE_BYTES + cloth.self_contact_pairs * PAIR_BYTES) + frames * FRAME_BYTES


def available_bytes() -> int | None:
    """MemAvailable from /proc/meminfo (None where there is none: no check)."""
    info = Path("/proc/meminfo")
    if not info.is_file():
        return None
    for line in info.read_text().splitlines():
        if line.startswith("MemAvailable:"):
            return int(line.split()[1]) * 1024
    return None


def check_fits(cfg: EnvCfg, available: int | None = None) -> None:
    """A ConfigError with the estimate and the largest ``num_envs`` that fits, if ``cfg`` does not fit."""
    if not cfg.sim.device.startswith("cpu"):
        return  # GPU memory is the device's to report
    have = available_bytes() if available is None else available
    if have is None:
        return
    per = bytes_per_env(cfg)
    need = per * cfg.num_envs
    if need > have:
        raise ConfigError(
            f"env.num_envs = {cfg.num_envs} needs ~{need / 2**30:.1f} GiB (~{per / 1e3:.0f} kB per env) "
            f"but {have / 2**30:.1f} GiB are available; at most {have // per} envs fit"
        )

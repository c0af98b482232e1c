"""Motion layer: the policy's DMP parameters -> absolute-frame x-z trajectories, and the probing motion."""

from clothfling.motion.dmp import (
    DmpParams,
    action_dim,
    decode_action,
    integrate,
    placement_trajectory,
    rollout,
)
from clothfling.motion.probing import probe_trajectory, sample_frames, sample_times

__all__ = [
    "DmpParams",
    "action_dim",
    "decode_action",
    "integrate",
    "placement_trajectory",
    "probe_trajectory",
    "rollout",
    "sample_frames",
    "sample_times",
]

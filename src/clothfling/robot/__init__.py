"""Robot layer: Panda kinematics (``panda``) and the dual-arm absolute/relative IK (``dual_arm``)."""

from clothfling.robot.dual_arm import (
    Feasibility,
    Scene,
    Tracking,
    absolute_relative,
    feasibility,
    make_scene,
    start_posture,
    track,
)
from clothfling.robot.panda import jacobian, limits, tcp_pose

__all__ = [
    "Feasibility",
    "Scene",
    "Tracking",
    "absolute_relative",
    "feasibility",
    "jacobian",
    "limits",
    "make_scene",
    "start_posture",
    "tcp_pose",
    "track",
]

"""Robot layer: Panda kinematics and tables (``panda``), the dual-arm absolute/relative IK (``dual_arm``),
the limit checker (``limits``) and the feasibility of a tracked placement (``feasibility``)."""

from clothfling.robot.dual_arm import Tracking, absolute_relative, start_posture, track
from clothfling.robot.feasibility import Feasibility, feasibility
from clothfling.robot.panda import jacobian, limits, tcp_pose
from clothfling.robot.scene import Scene, make_scene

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

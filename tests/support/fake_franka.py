"""A stand-in for pylibfranka that records everything it receives (tests of ``clothfling replay``).

``replay(..., client="support.fake_franka")`` imports it in each arm's process. Each arm appends to
``$FAKE_FRANKA_DIR/<host>.jsonl``: its connection, the start of joint position control and every
command; its present pose comes from ``$FAKE_FRANKA_DIR/pose_<host>.json`` (7 joint angles).
"""

import json
import os
from pathlib import Path

DIR_ENV = "FAKE_FRANKA_DIR"


class FrankaException(Exception):
    pass


class ControlException(FrankaException):
    pass


class NetworkException(FrankaException):
    pass


class CommandException(FrankaException):
    pass


class RealtimeException(FrankaException):
    pass


class InvalidOperationException(FrankaException):
    pass


class RealtimeConfig:
    kIgnore = 0


class ControllerMode:
    JointImpedance = 0


class JointPositions:
    def __init__(self, q):
        self.q, self.motion_finished = list(q), False


class _State:
    def __init__(self, q):
        self.q_d, self.q = list(q), list(q)


class _Period:
    def to_sec(self) -> float:
        return 0.001


def _log(host: str, entry: dict) -> None:
    with (Path(os.environ[DIR_ENV]) / f"{host}.jsonl").open("a") as f:
        f.write(json.dumps(entry) + "\n")


class _Control:
    def __init__(self, robot):
        self.robot = robot

    def readOnce(self):  # noqa: N802 (libfranka's name)
        return _State(self.robot.q), _Period()

    def writeOnce(self, cmd):  # noqa: N802
        _log(self.robot.host, {"q": cmd.q, "finished": cmd.motion_finished})
        self.robot.q = cmd.q


class Robot:
    def __init__(self, host: str, realtime):
        self.host = host
        self.q = json.loads((Path(os.environ[DIR_ENV]) / f"pose_{host}.json").read_text())
        _log(host, {"event": "connect"})

    def read_once(self):
        return _State(self.q)

    def start_joint_position_control(self, mode):
        _log(self.host, {"event": "start"})
        return _Control(self)


def received(folder: Path, host: str) -> list[dict]:
    """Everything arm ``host`` received, in order."""
    path = folder / f"{host}.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []

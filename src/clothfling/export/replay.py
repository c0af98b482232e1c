"""``clothfling replay``: stream an exported 1 kHz trajectory to two arms through libfranka, unchanged.

Client: ``pylibfranka`` (Franka's own Python bindings of libfranka, PyPI): ``start_joint_position_control``
then one ``readOnce`` / ``writeOnce`` per 1 ms control cycle, so every exported sample is one command and
nothing re-times it. ``franky-control`` 2.0 was tried first: its joint-position motions all go through
Ruckig (``JointMotion``, ``JointWaypointMotion``: re-timed) and its per-cycle callbacks only observe, so it
cannot stream samples as they are.

Each arm first moves from where it stands to the trajectory's first sample by a rest-to-rest quintic
slow enough for ``APPROACH_FRACTION`` of the FR3's velocity and acceleration limits (the exported motion
is not touched), then streams the samples on the robot's clock (a control cycle that came late, with a
period of n ms, advances n samples, as libfranka's own loops advance time by the period); the last one
carries ``motion_finished``. ``speed`` > 1 plays every speed-th sample (a motion speed-times faster:
velocities x speed, accelerations x speed^2); it needs ``limit_test``, for testing the robot's own refusal.
Each arm runs in its own process, so the two 1 kHz loops do not share a Python interpreter.

Nothing is trusted: ``preflight`` refuses a file before anything connects (NaN, the chosen robot's
joint and TCP limits on the exact stream, table, workspace, arm-to-arm distance:
``export.preflight``), and both arms connect and report their pose before either moves, so a first
sample far from either arm stops both.
"""

from __future__ import annotations

import importlib
import math
import multiprocessing as mp
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from clothfling.config import ConfigError
from clothfling.export.preflight import check_start, check_stream, stream_indices
from clothfling.robot import panda

APPROACH_FRACTION = 0.2
"""Share of the FR3's joint velocity and acceleration limits the move to the first sample may use."""
APPROACH_MIN_S = 1.0
"""Shortest move to the first sample [s]."""
CONNECT_TIMEOUT_S = 60.0


@dataclass
class ArmResult:
    """How one arm's replay ended."""

    host: str
    finished: bool
    commands: int  # 1 kHz commands sent (approach + trajectory)
    approach: int  # of which the move to the first sample
    message: str  # empty when finished; else libfranka's exception text (e.g. the reflex named)


def _pylibfranka():
    try:
        import pylibfranka
    except ImportError as err:
        raise ConfigError("replay needs pylibfranka: pip install 'clothfling[robot]'") from err
    return pylibfranka


def _errors(fr) -> tuple[type, ...]:
    """pylibfranka's exception types (a reflex or limit abort is a ControlException; none share a base)."""
    return (
        fr.FrankaException,
        fr.ControlException,
        fr.NetworkException,
        fr.CommandException,
        fr.RealtimeException,
        fr.InvalidOperationException,
    )


def _arrays(path: Path) -> dict[str, np.ndarray]:
    """The numeric arrays of an NPZ file; a ConfigError for anything else (a text file, a .npy, a
    truncated zip, pickled objects, which are never loaded)."""
    unreadable = f"{path} is not a readable NPZ of arrays; pass a cloth_<i>.npz from clothfling export"
    try:
        data = np.load(path, allow_pickle=False)
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise ConfigError(unreadable)
        with data:
            arrays = {k: data[k] for k in ("q", "t") if k in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile):
        raise ConfigError(unreadable) from None
    if any(not np.issubdtype(a.dtype, np.number) for a in arrays.values()):
        raise ConfigError(f"{path}: 't' and 'q' must be numeric arrays")
    return arrays


def load_joints(path: Path) -> np.ndarray:
    """(T, 14) [rad] joint positions of an exported trajectory (NPZ), checked for the 1 kHz layout."""
    if not path.is_file():
        raise ConfigError(f"trajectory {path} does not exist; pass a cloth_<i>.npz from clothfling export")
    data = _arrays(path)
    if "q" not in data or "t" not in data:
        raise ConfigError(f"{path} has no 't' and 'q' arrays; it is not a clothfling export")
    q, t = data["q"], data["t"]
    if q.ndim != 2 or q.shape[1] != 14 or t.ndim != 1 or len(t) != len(q):
        raise ConfigError(f"{path}: q must be (T, 14) with T = len(t); got {q.shape} and {t.shape}")
    if not np.allclose(np.diff(t), 1e-3, atol=1e-9):
        raise ConfigError(f"{path}: samples must be 1 ms apart (libfranka's control rate)")
    return q


def approach(q_from: np.ndarray, q_to: np.ndarray, hz: float = 1000.0) -> np.ndarray:
    """(N, 7) rest-to-rest quintic from q_from to q_to (7,) [rad] within APPROACH_FRACTION of FR3 limits."""
    lim = panda.limits(model="fr3")
    d = np.abs(q_to - q_from)  # (7,)
    vmax, amax = APPROACH_FRACTION * lim.qd_max.numpy(), APPROACH_FRACTION * lim.qdd_max.numpy()
    # quintic smoothstep: peak velocity 1.875 d / T, peak acceleration 5.7735 d / T^2
    duration = max(APPROACH_MIN_S, float(np.max(1.875 * d / vmax)), float(np.max(np.sqrt(5.7735 * d / amax))))
    u = np.linspace(0.0, 1.0, math.ceil(duration * hz) + 1)[:, None]
    return q_from + (q_to - q_from) * (u**3 * (10 - 15 * u + 6 * u**2))


def _connect(fr, host: str):
    """The arm at ``host`` and its present commanded joint pose (7,), read without sending anything."""
    robot = fr.Robot(host, fr.RealtimeConfig.kIgnore)
    return robot, np.array(robot.read_once().q_d)


def stream_arm(robot, fr, host: str, q: np.ndarray, speed: float) -> ArmResult:
    """Move from the arm's present pose to q[0], then command every ``speed``-th sample of q (T, 7) [rad]."""
    sent = n_app = 0
    try:
        control = robot.start_joint_position_control(fr.ControllerMode.JointImpedance)
        state, _ = control.readOnce()
        move = approach(np.array(state.q_d), q[0])  # (A, 7) from where it is now, exactly
        n_app = len(move)
        commands = np.concatenate([move, q[stream_indices(len(q), speed)]])  # (N, 7)
        k, last = 0, len(commands) - 1
        while True:
            cmd = fr.JointPositions(commands[k].tolist())
            cmd.motion_finished = k == last
            control.writeOnce(cmd)
            sent = k + 1
            if k == last:
                break
            _, period = control.readOnce()
            k = min(last, k + max(1, round(period.to_sec() * 1000.0)))  # the robot's clock: skip lost cycles
    except _errors(fr) as err:
        return ArmResult(host, False, sent, n_app, f"{type(err).__name__}: {err}")
    return ArmResult(host, True, sent, n_app, "")


def _worker(client: str, host: str, arm: int, q: np.ndarray, speed: float, ready, go, out) -> None:
    """One arm's process: connect, report the present pose, wait for the parent's go (both arms checked),
    stream. Always answers, so the parent never waits on a crashed child."""
    fr = importlib.import_module(client)
    try:
        robot, present = _connect(fr, host)
        ready.put((arm, present.tolist()))
        if not go.get(timeout=CONNECT_TIMEOUT_S):
            out.put(ArmResult(host, False, 0, 0, "not started: the start check refused the replay"))
            return
        out.put(stream_arm(robot, fr, host, q, speed))
    except Exception as err:  # a failed connect or any other error: still one line for the user
        ready.put((arm, None))
        out.put(ArmResult(host, False, 0, 0, f"{type(err).__name__}: {err}"))


def preflight(path: Path, speed: float, robot: str, limit_test: bool) -> np.ndarray:
    """The trajectory (T, 14) if it may be streamed at ``speed`` to ``robot`` arms; else a ConfigError
    naming the first problem (``export.preflight``), before anything connects."""
    from clothfling.config import EnvCfg, RobotCfg
    from clothfling.export.trajectory import scene_for

    if not (1.0 <= speed <= 100.0):
        raise ConfigError(f"--speed = {speed!r} is not allowed; allowed 1 to 100 (1 = as exported)")
    if speed > 1.0 and not limit_test:
        raise ConfigError(f"--speed = {speed!r} exceeds the exported motion; only with --limit-test")
    if robot not in panda.MODELS:
        raise ConfigError(f"--robot = {robot!r} is not allowed; choose one of {', '.join(panda.MODELS)}")
    q = load_joints(path)
    problems = check_stream(q, speed, robot, scene_for(EnvCfg(robot=RobotCfg(model=robot))), limit_test)
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise ConfigError(f"replay refused, nothing sent: {problems[0]}{more}")
    return q


def replay(
    path: Path,
    hosts: tuple[str, str],
    speed: float = 1.0,
    *,
    robot: str = "panda",
    limit_test: bool = False,
    client: str = "pylibfranka",
) -> list[ArmResult]:
    """Stream arm 1's 7 joints of the trajectory at ``path`` to hosts[0] and arm 2's to hosts[1] at once,
    after ``preflight``; both arms connect and report their pose, and neither moves unless both first
    samples are near them (``check_start``). ``client`` is the libfranka binding module."""
    if len(hosts) != 2 or hosts[0] == hosts[1]:
        raise ConfigError(f"--hosts must name two different arms (arm 1, arm 2); got {list(hosts)}")
    if client == "pylibfranka":
        _pylibfranka()
    q = preflight(path, speed, robot, limit_test)
    ctx = mp.get_context("spawn")
    ready, out = ctx.Queue(), ctx.Queue()
    gos = [ctx.Queue() for _ in hosts]
    procs = [
        ctx.Process(target=_worker, args=(client, h, i, q[:, 7 * i : 7 * i + 7], speed, ready, gos[i], out))
        for i, h in enumerate(hosts)
    ]
    for p in procs:
        p.start()
    present = dict(ready.get(timeout=CONNECT_TIMEOUT_S * 2) for _ in procs)
    refusal = next(
        (
            line
            for i in range(2)
            if present[i] is not None and (line := check_start(q[0, 7 * i : 7 * i + 7], present[i], i + 1))
        ),
        None,
    )
    go = refusal is None and all(v is not None for v in present.values())
    for g in gos:
        g.put(go)
    results = [out.get(timeout=CONNECT_TIMEOUT_S + len(q) / 1000.0 * 4) for _ in procs]
    for p in procs:
        p.join()
    if refusal is not None:
        raise ConfigError(f"replay refused, nothing sent: {refusal}")
    order = {h: i for i, h in enumerate(hosts)}
    return sorted(results, key=lambda r: order[r.host])


__all__ = ["ArmResult", "approach", "load_joints", "preflight", "replay", "stream_arm"]

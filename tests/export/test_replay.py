"""Replay against two franka-sim servers (FR3, --enforce-motion-limits) on loopback addresses.

Replay refuses a first sample more than 0.5 rad from an arm's pose (issue 35 item 1), and franka-sim's
arms start at its own pose (joint 4 at -1.57 rad, 0.79 rad from the Franka ready pose these
trajectories start at), so each replay here first puts both arms at its file's first sample, as a user
does before a replay (``_place``: replay's own approach move); one test checks the refusal on the servers.

franka-sim pins numpy 1.26 and MuJoCo 3.2, so it lives in its own venv: set CLOTHFLING_FRANKA_SIM_PYTHON
to that venv's python (``pip install franka-sim==1.1.7``). Its FR3 MJCF normally comes from
``robot_descriptions`` (a download, refused offline); the servers here load the FR3 URDF that franka-sim
ships, with its mesh geometry stripped (kinematics, inertia, friction kept; joint armature 0.1 and
damping 1 as in Menagerie's FR3, without which joint 7 is unstable at the 1 ms step).
"""

import dataclasses
import json
import os
import socket
import subprocess
import textwrap
import time

import numpy as np
import pytest

from clothfling.cli import main
from clothfling.config import ConfigError, EnvCfg
from clothfling.export.report import violations
from clothfling.export.run import _entry, write_trajectory
from clothfling.export.spline import with_rest
from clothfling.export.trajectory import export_episode, scene_for
from clothfling.robot import panda

pytestmark = pytest.mark.robot
pytest.importorskip("pylibfranka")
SIM_PYTHON = os.environ.get("CLOTHFLING_FRANKA_SIM_PYTHON")
if not SIM_PYTHON:
    pytest.skip("CLOTHFLING_FRANKA_SIM_PYTHON (a python with franka-sim) is not set", allow_module_level=True)

from clothfling.export.replay import _connect, load_joints, replay, stream_arm  # noqa: E402

HOSTS = ("127.0.0.11", "127.0.0.12")
DT = 1.0 / 120.0
SERVER = textwrap.dedent(
    """
    import os, re, sys, xml.etree.ElementTree as ET
    import mujoco, franka_sim
    urdf = ET.parse(os.path.join(os.path.dirname(franka_sim.__file__), "models", "fr3.urdf")).getroot()
    for link in urdf.iter("link"):
        for el in link.findall("visual") + link.findall("collision"):
            link.remove(el)
    mjcf = sys.argv[2]
    mujoco.mj_saveLastXML(mjcf, mujoco.MjModel.from_xml_string(ET.tostring(urdf, encoding="unicode")))
    text = re.sub(r'<joint name="(joint\\d)"', r'<joint armature="0.1" name="\\1"', open(mjcf).read())
    open(mjcf, "w").write(re.sub(r'damping="[0-9.]+"', 'damping="1"', text))
    os.environ["FR3_MJCF"] = mjcf
    from franka_sim import FrankaSimServer
    kw = dict(enable_gripper=False, physics="mujoco", enforce_motion_limits=True)
    FrankaSimServer(host=sys.argv[1], **kw).start()
    """
)


def _wait_for(host: str, port: int = 1337, seconds: float = 90.0) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        with socket.socket() as s:
            s.settimeout(0.5)
            if s.connect_ex((host, port)) == 0:
                return
        time.sleep(0.5)
    raise TimeoutError(f"franka-sim on {host}:{port} did not come up in {seconds} s")


@pytest.fixture(scope="module")
def servers(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sim")
    procs = [
        subprocess.Popen(
            [SIM_PYTHON, "-c", SERVER, h, str(tmp / f"fr3_{i}.xml")],
            stdout=(tmp / f"server_{i}.log").open("w"),
            stderr=subprocess.STDOUT,
        )
        for i, h in enumerate(HOSTS)
    ]
    try:
        for h in HOSTS:
            _wait_for(h)
        yield tmp
    finally:
        for p in procs:
            p.terminate()
            p.wait(timeout=30)


@pytest.fixture(scope="module")
def fr3_run(tmp_path_factory):
    """The ci preset trained for an FR3 (``robot.model = "fr3"``: the env time-scales into its tables)."""
    from clothfling.presets import train_preset
    from clothfling.rl.train import train

    cfg = train_preset("ci")
    robot = dataclasses.replace(cfg.env.robot, model="fr3")
    run = tmp_path_factory.mktemp("fr3") / "run"
    train(dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, robot=robot)), run, progress=False)
    return run


def _pose(host: str) -> np.ndarray:
    import pylibfranka as fr

    robot, q = _connect(fr, host)
    del robot  # one client at a time
    return q


def _place(path, offset: np.ndarray | None = None) -> None:
    """Move both arms to the first sample of the trajectory at ``path`` (+ ``offset`` (14,) [rad]) with
    replay's own approach move (a quintic within 20 % of the FR3's limits), from wherever they are."""
    import pylibfranka as fr

    q0 = load_joints(path)[0] + (0.0 if offset is None else offset)  # (14,)
    for i, host in enumerate(HOSTS):
        robot, _ = _connect(fr, host)
        robot.automatic_error_recovery()  # after a test's refused (aborted) motion
        r = stream_arm(robot, fr, host, q0[None, 7 * i : 7 * i + 7], 1.0)
        del robot
        assert r.finished, r.message
        assert np.abs(_pose(host) - q0[7 * i : 7 * i + 7]).max() < 0.01  # where the sim holds it (mrad off)


def _replay(path, *args, **kw):
    _place(path)
    return replay(path, HOSTS, *args, **kw)


def _exported(tmp, amplitude: float, hz: float) -> tuple:
    """A trajectory in export format: both arms' joint 4 and 7 swing from Q_READY, at rest at both ends."""
    t = np.arange(round(1.0 / hz / DT) + 1) * DT
    wave = (1 - np.cos(2 * np.pi * hz * t))[:, None] / 2  # (K, 1), one period
    amp = np.zeros(14)
    amp[[3, 6, 10, 13]] = amplitude
    q = with_rest(np.array(panda.Q_READY * 2) + amp * wave, 30, 30)
    ex = export_episode(q, DT, scene_for(EnvCfg()))
    write_trajectory(tmp / "wave", ex)
    return tmp / "wave.npz", _entry(ex, 0.6, 0.0)


def test_exported_trajectory_runs_to_the_end_and_3x_is_refused(servers):
    """0.3 rad at 0.6 Hz: within every FR3 limit (ours agree); 3x faster breaks acceleration (9x)."""
    path, entry = _exported(servers, 0.3, 0.6)
    assert not violations(entry["limits"], "fr3", "wave")
    for r in _replay(path, 1.0):
        assert r.finished, r.message
    assert entry["limits"]["fr3"]["qdd"]["ratio"] * 9 > 1.0
    _place(path)
    assert main(["replay", str(path), "--hosts", *HOSTS]) == 0  # the command, as a user runs it
    for r in _replay(path, 3.0, limit_test=True):
        assert not r.finished and "aborted by reflex" in r.message and "joint_motion_generator" in r.message


def test_the_server_refuses_where_our_fr3_check_does(servers):
    """0.6 rad at 1 Hz: 11.8 rad/s^2 against the FR3's 10 (velocity 1.9 of 2.62 rad/s is fine).

    The server aborts at the first command over its acceleration limit, which it computes from the
    commands themselves; our 1 kHz spline derivatives name the same sample (within 3 ms: the abort shows
    on the read after the write that caused it).
    """
    path, entry = _exported(servers, 0.6, 1.0)
    assert not entry["limits"]["fr3"]["qdd"]["ok"] and entry["limits"]["fr3"]["qd"]["ok"]
    ddq = np.load(path)["ddq"]  # (T, 14)
    fr3 = panda.limits(model="fr3").qdd_max.numpy()
    for arm, r in enumerate(_replay(path, 1.0, limit_test=True)):
        assert not r.finished and "joint_motion_generator" in r.message, r.message
        first = np.flatnonzero((np.abs(ddq[:, 7 * arm : 7 * arm + 7]) > fr3).any(1))[0]
        assert abs(r.commands - r.approach - first) <= 3, (r.commands, r.approach, first)


def test_a_trained_policy_trajectory_is_refused_where_its_report_says(servers, fr3_run, tmp_path):
    """The policy's episode with its probe breaks the FR3's 10 rad/s^2: the probe alone does, on arm 2
    joint 7 at ~0.6 s (1.16x, whatever the policy), so the server aborts each arm at the first sample its
    report gives as over the FR3 acceleration limit."""
    out = tmp_path / "traj"
    argv = ["export", str(fr3_run), "--cloths", "1", "--out", str(out), "--robot", "fr3"]
    assert main([*argv, "--allow-violations"]) == 0
    limits = json.loads((out / "report.json").read_text())["cloths"][0]["limits"]["fr3"]
    assert not limits["qdd"]["ok"]
    t = np.load(out / "cloth_000.npz")["t"]
    first = int(np.argmin(np.abs(t - limits["qdd"]["first_over_t_s"])))
    results = _replay(out / "cloth_000.npz", 1.0, limit_test=True)
    for r in results:
        assert not r.finished and "joint_motion_generator" in r.message, r.message
    assert min(abs(r.commands - r.approach - first) for r in results) <= 3


def test_a_policy_trained_for_the_fr3_runs_to_the_end_and_3x_is_refused(servers, fr3_run, tmp_path):
    """Issue 16 item 3 with a trained policy: its placement (``--placement-only``: the probe is over the
    FR3's acceleration, see above) exported for a cloth meets every FR3 limit in our report, runs to the
    end on both servers, and 3x faster (qdd x 9) is refused by the servers' own limit check."""
    out = tmp_path / "traj"
    argv = ["export", str(fr3_run), "--cloths", "1", "--out", str(out), "--placement-only"]
    assert main(argv) == 0  # no --allow-violations: the file is written only if FR3 ok
    report = json.loads((out / "report.json").read_text())
    assert report["robot_checked"] == report["robot_trained"] == "fr3" and report["placement_only"]
    fr3 = report["cloths"][0]["limits"]["fr3"]
    assert all(w["ok"] for w in fr3.values()), fr3
    assert fr3["qdd"]["ratio"] * 9 > 1.0
    for r in _replay(out / "cloth_000.npz", 1.0, robot="fr3"):
        assert r.finished, r.message
        assert r.commands - r.approach == report["cloths"][0]["samples_1khz"]
    for r in _replay(out / "cloth_000.npz", 3.0, robot="fr3", limit_test=True):
        assert not r.finished and "aborted by reflex" in r.message and "joint_motion_generator" in r.message


def test_a_start_far_from_an_arm_is_refused_and_neither_arm_moves(servers):
    """Arm 2 left 0.8 rad off the first sample on joint 4: the replay is refused in one line after both
    arms reported their pose, and neither server received a motion (both poses unchanged)."""
    path, _ = _exported(servers, 0.3, 0.6)
    offset = np.zeros(14)
    offset[10] = 0.8
    _place(path, offset)
    before = [_pose(h) for h in HOSTS]
    with pytest.raises(ConfigError, match="arm 2 joint 4 is 0.800 rad from the trajectory's first sample"):
        replay(path, HOSTS, 1.0)
    for h, q in zip(HOSTS, before, strict=True):
        assert np.abs(_pose(h) - q).max() < 0.01  # not moved (the approach alone is 0.8 rad)

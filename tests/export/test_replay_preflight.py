"""``clothfling replay`` refuses before it connects (issue 35 item 1), tested against a recording fake arm.

Each case is a 1 kHz trajectory from the Franka ready pose with one smooth change that breaks one
thing; the fake arm (``fake_franka``) records every command it receives, and a refused file leaves it
with nothing (not even a connection, except the start check, which reads the pose first).
"""

import json

import numpy as np
import pytest

from clothfling.cli import main
from clothfling.config import ConfigError
from clothfling.export.replay import replay
from clothfling.robot import panda
from support import fake_franka

HOSTS = ("arm-a", "arm-b")
T = 4001  # 4 s at 1 kHz
Q0 = np.array(panda.Q_READY * 2, dtype=float)  # (14,) both arms at the ready pose


def _s(t0: float, t1: float) -> np.ndarray:
    """(T,) quintic 0 -> 1 between t0 and t1 [s], at rest at both ends."""
    u = np.clip((np.arange(T) * 1e-3 - t0) / (t1 - t0), 0, 1)
    return u**3 * (10 - 15 * u + 6 * u * u)


def _moved(moves: dict[int, float], t0: float = 0.5, t1: float = 3.5) -> np.ndarray:
    """(T, 14) from Q0, each column moved by its amount along ``_s``."""
    q = np.tile(Q0, (T, 1))
    for col, amount in moves.items():
        q[:, col] += amount * _s(t0, t1)
    return q


def _jerky() -> np.ndarray:
    """Arm 1 joint 7 with a bang-bang acceleration of +-10 rad/s^2 for 20 ms: jerk 20,000 rad/s^3."""
    acc = np.zeros(T)
    acc[1000:1020], acc[1020:1040] = 10.0, -10.0
    q = np.tile(Q0, (T, 1))
    q[:, 6] += np.cumsum(np.cumsum(acc) * 1e-3) * 1e-3
    return q


def _nan() -> np.ndarray:
    q = np.tile(Q0, (T, 1))
    q[1234, 10] = np.nan
    return q


CASES = {
    "nan": (_nan(), "arm 2 joint 4 is nan at sample 1234 (t = 1.234 s): not a number"),
    "position": (_moved({6: 3.2}), "q limit broken at arm 1 joint 7"),
    "velocity": (_moved({6: -3.2}, 0.5, 2.0), "qd limit broken at arm 1 joint 7"),
    "acceleration": (_moved({1: 0.4}, 0.5, 0.9), "qdd limit broken at arm 1 joint 2"),
    "jerk": (_jerky(), "jerk limit broken at arm 1 joint 7"),
    "table": (_moved({1: 2.3, 3: 0.5, 5: 1.2}), "arm 1 TCP at z = "),
    "workspace": (_moved({0: -2.8}), "arm 1 TCP y = "),
    "arm-arm": (_moved({1: 1.4, 3: 1.4, 8: 1.4, 10: 1.4}), "arm 1 link"),
    # every joint within its velocity, acceleration and jerk limits, the TCP over its own (searched for)
    "tcp-speed": (
        _moved({0: 0.516, 1: -0.288, 2: 0.348, 3: 0.591, 4: 0.478, 5: 0.47, 6: 0.622}, 0.5, 1.1),
        "panda cart_speed limit broken at arm 1 TCP",
    ),
    "tcp-acceleration": (
        _moved({0: 0.049, 1: -0.028, 2: 0.036, 3: 0.046, 4: 0.055, 5: 0.066}, 0.5, 0.65),
        "panda cart_acc limit broken at arm 1 TCP",
    ),
}


def _file(tmp_path, q: np.ndarray):
    path = tmp_path / "cloth_000.npz"
    np.savez(path, t=np.arange(len(q)) * 1e-3, q=q)
    return path


@pytest.fixture
def arms(tmp_path, monkeypatch):
    """Two fake arms at the ready pose; returns their recording folder."""
    folder = tmp_path / "arms"
    folder.mkdir()
    monkeypatch.setenv(fake_franka.DIR_ENV, str(folder))
    for i, host in enumerate(HOSTS):
        (folder / f"pose_{host}.json").write_text(json.dumps(Q0[7 * i : 7 * i + 7].tolist()))
    return folder


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_bad_stream_is_refused_in_one_line_and_nothing_is_sent(case, tmp_path, arms, capsys):
    q, named = CASES[case]
    path = _file(tmp_path, q)
    with pytest.raises(ConfigError, match="replay refused, nothing sent") as err:
        replay(path, HOSTS, client="support.fake_franka")
    assert named in str(err.value), str(err.value)
    assert all(not fake_franka.received(arms, h) for h in HOSTS)  # not even a connection
    assert main(["replay", str(path), "--hosts", *HOSTS]) == 2  # the command: exit 2, one line
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and named in lines[0], lines


def test_the_limit_checks_are_the_chosen_robots(tmp_path, arms):
    """0.4 rad in 0.45 s on arm 1 joint 6: 11.4 rad/s^2, within the Panda's 20 and over the FR3's 10."""
    path = _file(tmp_path, _moved({5: 0.4}, 0.5, 0.95))
    replay(path, HOSTS, robot="panda", client="support.fake_franka")
    with pytest.raises(ConfigError, match="fr3 qdd limit broken at arm 1 joint 6"):
        replay(path, HOSTS, robot="fr3", client="support.fake_franka")


def test_speed_above_one_needs_the_limit_test_flag(tmp_path, arms):
    path = _file(tmp_path, _moved({0: 0.2}))
    with pytest.raises(ConfigError, match="only with --limit-test"):
        replay(path, HOSTS, speed=2.0, client="support.fake_franka")
    assert all(not fake_franka.received(arms, h) for h in HOSTS)
    results = replay(path, HOSTS, speed=2.0, limit_test=True, client="support.fake_franka")
    assert all(r.finished for r in results)


def test_a_first_sample_far_from_either_arm_stops_both(tmp_path, arms):
    (arms / f"pose_{HOSTS[1]}.json").write_text(json.dumps((Q0[7:] + [0, 0, 0.8, 0, 0, 0, 0]).tolist()))
    with pytest.raises(ConfigError, match="arm 2 joint 3 is 0.800 rad from the trajectory's first sample"):
        replay(_file(tmp_path, _moved({0: 0.2})), HOSTS, client="support.fake_franka")
    for h in HOSTS:  # both connected and read their pose; neither was started or commanded
        assert fake_franka.received(arms, h) == [{"event": "connect"}]


def test_a_valid_stream_reaches_both_arms_whole(tmp_path, arms):
    q = _moved({0: 0.3, 7: -0.3})
    results = replay(_file(tmp_path, q), HOSTS, client="support.fake_franka")
    for i, (r, h) in enumerate(zip(results, HOSTS, strict=True)):
        got = fake_franka.received(arms, h)
        commands = [e for e in got if "q" in e]
        assert r.finished and got[:2] == [{"event": "connect"}, {"event": "start"}]
        assert len(commands) == r.commands == r.approach + T
        assert np.allclose([c["q"] for c in commands[r.approach :]], q[:, 7 * i : 7 * i + 7], atol=0)
        assert commands[-1]["finished"] and not any(c["finished"] for c in commands[:-1])

"""1 kHz trajectory export: the spline along the samples, rest at both ends, derivatives, limit report.

The bounded quintic's own properties (derivative bound, error at the samples, the acceleration step the
interpolating quintic overshoots) are in tests/export/test_export_spline.py.
"""

import json
import math

import numpy as np
import pytest
import torch

from clothfling.cli import main
from clothfling.config import ConfigError, EnvCfg
from clothfling.export.replay import approach, load_joints, replay
from clothfling.export.report import violations
from clothfling.export.run import _entry
from clothfling.export.spline import REST_S, resample, rest_frames, with_rest
from clothfling.export.trajectory import (
    TCP_TOL,
    episode_samples,
    export_episode,
    moving_part,
    probe_joints,
    scene_for,
)
from clothfling.presets import train_preset
from clothfling.rl.train import train
from clothfling.robot import panda
from clothfling.robot.dual_arm import start_posture

torch.set_num_threads(1)
DT = 1.0 / 120.0
CFG = EnvCfg()
SCENE = scene_for(CFG)
READY = np.array(panda.Q_READY * 2)  # (14,) [rad] both arms at Franka's ready pose


def _wave(amplitude: np.ndarray, hz: float, seconds: float) -> np.ndarray:
    """(K, 14) samples at 120 Hz: READY + amplitude (1 - cos 2 pi f t) / 2, at rest at both ends."""
    t = np.arange(round(seconds / DT) + 1) * DT
    return READY + amplitude * (1 - np.cos(2 * math.pi * hz * t))[:, None] / 2


@pytest.mark.parametrize("beta", [None, 0.0, 1.0])
def test_spline_keeps_the_samples_clock_and_rests(beta):
    """Every spline (interpolating: None; bounded: 0, 1) on the samples' 120 Hz clock, at rest at the ends."""
    rng = np.random.default_rng(0)
    q = with_rest(READY + 0.05 * np.cumsum(rng.standard_normal((200, 14)), 0) * DT, 30, 30)  # (260, 14)
    tr = resample(q, DT, beta=beta)
    if beta is None:
        np.testing.assert_allclose(tr.spline(tr.knot_t), tr.knot_q, atol=1e-12)  # exact at each sample time
    np.testing.assert_allclose(tr.knot_t, np.arange(len(tr.knot_q)) * DT, atol=1e-12)  # 120 Hz kept
    np.testing.assert_allclose(tr.knot_q[: len(q)], q)  # the samples, in order, then end padding only
    assert np.all(tr.knot_q[len(q) :] == q[-1])
    np.testing.assert_allclose(np.diff(tr.t), 1e-3, atol=1e-12)  # the 1 kHz grid, last sample = last knot
    assert tr.t[-1] == tr.knot_t[-1] and round(tr.t[-1] * 1000) == len(tr.t) - 1
    np.testing.assert_allclose(tr.q[[0, -1]], tr.knot_q[[0, -1]], atol=1e-12)  # from and to the samples
    for d in (tr.dq, tr.ddq):  # commands start and end at rest
        assert np.abs(d[[0, -1]]).max() < 1e-9


def test_derivatives_match_finite_differences():
    """dq, ddq, jerk are the spline's own: a central difference of f at h = 1 ms errs by h^2 |f^(3)| / 6.

    The bound is Taylor's with the spline's own third derivative of each f (the quintic is C4 and its
    5th derivative piecewise constant, so it holds for q, dq and ddq); 1 % and 1e-9 cover rounding.
    """
    amp = np.linspace(0.05, 0.3, 14)
    tr = resample(with_rest(_wave(amp, 1.5, 2.0), 30, 30), DT)  # the bounded quintic, as exported
    h = np.diff(tr.t).mean()
    third = [tr.jerk, tr.spline(tr.t, 4), tr.spline(tr.t, 5)]  # f^(3) of q, dq, ddq
    for f, df, f3 in zip((tr.q, tr.dq, tr.ddq), (tr.dq, tr.ddq, tr.jerk), third, strict=True):
        central = (f[2:] - f[:-2]) / (2 * h)  # (T-2, 14)
        bound = 1.01 * h**2 / 6 * np.abs(f3).max(0) + 1e-9 * np.abs(df).max()
        assert np.all(np.abs(central - df[1:-1]).max(0) <= bound)
        assert np.abs(df).max() > 1.0  # a real motion, not a flat line


def test_probe_episode_tracks_the_tcp_and_rests():
    """The real probe at 1 kHz: TCP within 0.5 mm of the samples at and between them, rest at the ends."""
    q0 = start_posture(torch.tensor([CFG.robot.home_xz]), CFG.robot)[0]  # (14,)
    probe = probe_joints(CFG, q0).double().numpy()  # (361, 14)
    samples = episode_samples(None, probe, DT)
    n = rest_frames(REST_S, DT)
    assert len(samples) == len(probe) + 2 * n and np.all(samples[:n] == probe[0])
    ex = export_episode(samples, DT, SCENE)
    assert ex.traj.prefilter == 0.0  # the bounded spline meets the TCP tolerance (0.11 mm here)
    assert ex.knot_tcp_error < TCP_TOL and ex.between_tcp_dev < TCP_TOL
    assert ex.tcp.shape == (len(ex.traj.t), 2, 3)
    assert np.abs(ex.traj.dq[: int(0.2 * 1000)]).max() < 1e-3  # the rest before the probe is a rest
    entry = _entry(ex, 0.6, 0.9)
    assert entry["limits"]["panda"]["q"]["ok"]  # the IK keeps joints inside the Panda's position limits
    assert entry["end_speed_rad_s"][0] < 1e-9 and entry["end_speed_rad_s"][1] < 1e-9


def test_too_fast_trajectory_is_refused_naming_arm_joint_and_time():
    """Arm 2 joint 3 swings 1.2 rad at 1.25 Hz: peak 4.7 rad/s against the Panda's 2.175 rad/s."""
    amp = np.zeros(14)
    amp[7 + 2] = 1.2
    q = with_rest(_wave(amp, 1.25, 0.8), 30, 30)
    ex = export_episode(q, DT, SCENE)
    entry = _entry(ex, 0.6, 0.9)
    lines = violations(entry["limits"], "panda", "cloth_007")
    qd = entry["limits"]["panda"]["qd"]
    assert (qd["arm"], qd["joint"], qd["ok"]) == (2, 3, False)
    x = math.pi * 1.25 * DT  # the bounded quintic damps a sine of f by sinc(pi f h)^6 (-0.1 % here)
    assert qd["value"] == pytest.approx(1.2 * math.pi * 1.25 * (math.sin(x) / x) ** 6, rel=1e-4)
    assert qd["t_s"] == pytest.approx(30 * DT + 0.2, abs=2e-3)  # the wave's steepest point
    assert qd["margin"] == pytest.approx(2.175 - qd["value"])
    line = next(x for x in lines if " qd " in x)
    assert line.startswith("cloth_007: panda qd limit broken at arm 2 joint 3, t = 0.450 s")
    assert "against 2.175 rad/s" in line
    first = np.flatnonzero(np.abs(ex.traj.dq[:, 9]) > 2.175)[0]  # where a robot's check would trip first
    assert qd["first_over_t_s"] == pytest.approx(ex.traj.t[first]) and qd["first_over_t_s"] < qd["t_s"]
    assert f"first over the limit at t = {ex.traj.t[first]:.3f} s" in line
    # the same motion 4x slower passes every Panda limit
    slow = export_episode(with_rest(_wave(amp, 1.25 / 4, 3.2), 30, 30), DT, SCENE)
    assert not violations(_entry(slow, 0.6, 0.9)["limits"], "panda", "cloth_007")


def test_moving_part_drops_the_held_tail():
    q = np.repeat(READY[None], 10, 0)
    q[3:6] += 0.1 * np.arange(1, 4)[:, None]
    q[6:] = q[5]
    assert len(moving_part(q)) == 6 and len(moving_part(np.repeat(READY[None], 4, 0))) == 1


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("export") / "ci"
    train(train_preset("ci"), out, progress=False)
    return out


def test_cli_export_writes_files_and_a_consistent_report(run, tmp_path, capsys):
    out = tmp_path / "traj"
    assert main(["export", str(run), "--cloths", "2", "--out", str(out), "--allow-violations"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["n_cloths"] == 2 and report["rate_hz"] == 1000 and report["sample_hz"] == 120
    assert set(report["tables"]) == {"panda", "fr3"}
    lines = capsys.readouterr().out.splitlines()
    assert sum(line.startswith("cloth_") for line in lines) == 2
    for model in ("panda", "fr3"):  # each limit counted on its own; every limit met = passed
        by_limit = report["passed_by_limit"][model]
        for kind, n in by_limit.items():
            assert n == sum(c["limits"][model][kind]["ok"] for c in report["cloths"]), (model, kind)
        assert report["passed"][model] <= min(by_limit.values())
    within = ", ".join(f"{k} {n}" for k, n in report["passed_by_limit"]["panda"].items())
    assert f"clothfling: within each panda limit: {within}" in lines
    for i, c in enumerate(report["cloths"]):
        data = np.load(out / c["file"])
        assert set(data.files) == {"t", "q", "dq", "ddq", "jerk", "tcp"}
        assert data["q"].shape == (len(data["t"]), 14) and data["tcp"].shape == (len(data["t"]), 2, 3)
        assert c["duration_s"] > 3.0 + 2 * REST_S  # probe + placement + rests
        assert c["knot_tcp_error_m"] < 5e-4 and c["between_knots_tcp_dev_m"] < 5e-4
        header = (out / f"cloth_{i:03d}.csv").read_text().split("\n", 1)[0]
        assert header.startswith("t [s],q1_1 [rad]") and "jerk2_7 [rad/s^3]" in header
        broken = not all(w["ok"] for w in c["limits"]["panda"].values())
        assert (out / f"cloth_{i:03d}.violations.txt").is_file() == broken
    # without --allow-violations, a trajectory over the Panda limits is not written and the exit is 1
    strict = tmp_path / "strict"
    any_broken = any(not all(w["ok"] for w in c["limits"]["panda"].values()) for c in report["cloths"])
    if any_broken:
        with pytest.raises(SystemExit) as stop:
            main(["export", str(run), "--cloths", "2", "--out", str(strict)])
        assert stop.value.code == 1
        assert "limit broken at arm" in capsys.readouterr().err
    else:
        assert main(["export", str(run), "--cloths", "2", "--out", str(strict)]) == 0
    again = json.loads((strict / "report.json").read_text())
    for c in again["cloths"]:
        broken = not all(w["ok"] for w in c["limits"]["panda"].values())
        assert (c["file"] is None) == broken


def test_cli_export_bad_input_exits_2(run, tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    assert main(["export", str(run), "--out", str(tmp_path / "f")]) == 2
    assert "--out" in capsys.readouterr().err
    assert main(["export", str(run), "--cloths", "0", "--out", str(tmp_path / "o")]) == 2
    assert "eval.n_cloths" in capsys.readouterr().err


def test_replay_approach_is_gentle_and_inputs_are_checked(tmp_path):
    """The move to a trajectory's start uses at most 20 % of the FR3's joint velocity and acceleration."""
    q0 = np.array(panda.Q_READY)
    q1 = q0 + np.array([1.0, -0.5, 0.3, 0.4, -1.0, 0.6, 2.0])
    move = approach(q0, q1)  # (N, 7) at 1 kHz
    fr3 = panda.limits(model="fr3")
    assert np.allclose(move[0], q0) and np.allclose(move[-1], q1)
    assert np.all(np.abs(np.diff(move, axis=0)).max(0) * 1e3 <= 0.2 * fr3.qd_max.numpy() * 1.01)
    assert np.all(np.abs(np.diff(move, 2, axis=0)).max(0) * 1e6 <= 0.2 * fr3.qdd_max.numpy() * 1.01)
    with pytest.raises(ConfigError, match="does not exist"):
        load_joints(tmp_path / "x.npz")
    np.savez(tmp_path / "bad.npz", t=np.arange(5) * 0.002, q=np.zeros((5, 14)))
    with pytest.raises(ConfigError, match="1 ms apart"):
        load_joints(tmp_path / "bad.npz")
    with pytest.raises(ConfigError, match="two different arms"):
        replay(tmp_path / "bad.npz", ("127.0.0.11", "127.0.0.11"))

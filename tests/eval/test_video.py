"""Rollout video: frame count and size read back from mp4 and gif, FK consistency, camera and shading."""

import imageio.v3 as iio
import numpy as np
import pytest
import torch

from clothfling.eval.video import BACK, FRONT, PANEL_PX, arm_points, camera, render_rollout, shade

torch.set_num_threads(1)


@pytest.mark.parametrize(("suffix", "envs"), [(".mp4", (0,)), (".gif", (1, 3))])
def test_video_frame_count_and_size(ci_rollout, tmp_path, suffix, envs):
    env, tris = ci_rollout
    path = render_rollout(
        env.recording,
        env.cfg.robot,
        tmp_path / "new" / f"v{suffix}",
        envs=envs,
        triangles=tris,
        progress=False,
    )
    frames = iio.imread(path, index=None)  # (F, H, W, 3)
    assert frames.shape[0] == len(env.recording.t)
    assert frames.shape[1:3] == (PANEL_PX[1] * len(envs), PANEL_PX[0] * 2)
    # The scene is drawn: cloth colours are present, not a blank canvas.
    assert frames[..., :3].std() > 10


def test_bad_path_or_env_raises_before_rendering(ci_rollout, tmp_path):
    env, tris = ci_rollout
    with pytest.raises(ValueError, match=r"\.mp4 or \.gif"):
        render_rollout(env.recording, env.cfg.robot, tmp_path / "v.avi", triangles=tris, progress=False)
    with pytest.raises(ValueError, match="envs"):
        render_rollout(env.recording, env.cfg.robot, tmp_path / "v.gif", envs=(9,), triangles=tris)
    with pytest.raises(ValueError, match="view"):
        render_rollout(env.recording, env.cfg.robot, tmp_path / "v.gif", views=("front",), triangles=tris)
    assert not (tmp_path / "v.gif").exists()


def test_arm_tcp_matches_recorded_tcp(ci_rollout):
    """The drawn arms end where the env's own IK put the TCPs (same FK, base poses and tool)."""
    env, _ = ci_rollout
    pts = arm_points(env.recording.q, env.cfg.robot)  # (F, E, 2, 10, 3)
    tcp = env.recording.tcp_w.double().numpy()  # (F, E, 2, 3)
    # float32 TCPs from the env, so agreement to ~1e-6 m; 1e-5 leaves room.
    np.testing.assert_allclose(pts[..., -1, :], tcp, atol=1e-5)
    # Feet on the ground under the bases.
    np.testing.assert_allclose(pts[..., 0, 2], 0.0)


@pytest.mark.parametrize("view", ["side", "top"])
def test_camera_is_orthonormal(view):
    cam = camera(view)
    np.testing.assert_allclose(cam @ cam.T, np.eye(3), atol=1e-12)
    # Screen x, screen y and depth-into-the-screen form a left-handed frame.
    assert np.linalg.det(cam) == pytest.approx(-1.0)


def test_top_view_looks_down_with_x_right():
    np.testing.assert_allclose(camera("top"), [[1, 0, 0], [0, 1, 0], [0, 0, -1]], atol=1e-12)


def test_shade_colours_front_and_back_apart():
    """A triangle and its reverse winding get different hues and the same Lambert brightness."""
    tri = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], dtype=float)  # normal +z
    cam = camera("top")  # looks along -z, so +z faces the camera
    front, back = shade(tri, cam)[0], shade(tri[:, ::-1], cam)[0]
    np.testing.assert_allclose(front / FRONT, back / BACK)  # one brightness (two-sided Lambert)
    assert 0.0 < (front / FRONT)[0] <= 1.0
    assert not np.allclose(front, back)

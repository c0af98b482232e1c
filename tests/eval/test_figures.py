"""Figures 2-4 and coverage vs length: each writes a sane PNG; the smoothing and binning are exact."""

import csv

import numpy as np
import pytest
import torch
from matplotlib.image import imread

from clothfling.eval import figures as F

torch.set_num_threads(1)


def _check_png(path, min_px=(300, 500)):
    """The PNG exists, has content, and is of a size a report can show."""
    img = imread(path)  # (H, W, 4) float
    h, w = img.shape[:2]
    assert min_px[0] <= h <= 3000 and min_px[1] <= w <= 4000, (h, w)
    assert img[..., :3].std() > 0.05  # not blank
    return img


def _write_metrics(path, n, seed):
    rng = np.random.default_rng(seed)
    cols = ["iteration", "episodes", *(c for c, _ in F.FIG2_PANELS), "reward/area_weighted"]
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for i in range(n):
            w.writerow([i, 64 * (i + 1), *(1 - np.exp(-i / 20) + 0.1 * rng.random(len(cols) - 2))])
    return path


def test_fig2_learning_curves(tmp_path):
    runs = {m: _write_metrics(tmp_path / f"{m}.csv", 60, k) for k, m in enumerate(("full", "static-start"))}
    _check_png(F.fig2_learning_curves(runs, tmp_path / "fig2.png"))


def test_fig2_needs_runs(tmp_path):
    with pytest.raises(ValueError, match="empty"):
        F.fig2_learning_curves({}, tmp_path / "fig2.png")


def test_running_average_matches_a_loop():
    x = np.array([1.0, 2.0, np.nan, 4.0, 5.0, 6.0])
    want = []
    for i in range(len(x)):
        w = x[max(0, i + 1 - 3) : i + 1]
        want.append(np.nanmean(w))
    np.testing.assert_allclose(F.running_average(x, 3), want)


def test_fig3_rollout(ci_rollout, tmp_path):
    env, tris = ci_rollout
    path = F.fig3_rollout(env.recording, 0, tmp_path / "fig3.png", triangles=tris, robot_cfg=env.cfg.robot)
    _check_png(path)
    path = F.fig3_rollout(
        env.recording,
        1,
        tmp_path / "fig3b.png",
        times=(0.5, 1.0, 3.0),
        triangles=tris,
        abs_xz=env.last.abs_xz[1],
        dt=env.cfg.sim.frame_dt,
    )
    _check_png(path)


def test_fig3_abs_xz_needs_dt(ci_rollout, tmp_path):
    env, tris = ci_rollout
    with pytest.raises(ValueError, match="dt"):
        F.fig3_rollout(env.recording, 0, tmp_path / "x.png", triangles=tris, abs_xz=env.last.abs_xz[0])


def test_fig4_envs(ci_rollout, tmp_path):
    env, tris = ci_rollout
    path = F.fig4_envs(
        env.recording,
        range(4),
        env.lengths,
        tmp_path / "fig4.png",
        triangles=tris,
        coverage=env.last.coverage_height_aware,
    )
    _check_png(path)


def test_binned_mean_known_answer():
    x = np.array([0.0, 0.1, 0.9, 1.0])
    y = np.array([1.0, 3.0, 5.0, 7.0])
    c, m, s = F.binned_mean(x, y, np.array([0.0, 0.5, 1.0 + 1e-9]))
    np.testing.assert_allclose(c, [0.25, 0.75], atol=1e-8)
    np.testing.assert_allclose(m, [2.0, 6.0])
    np.testing.assert_allclose(s, [1.0 / np.sqrt(2), 1.0 / np.sqrt(2)])


def test_coverage_vs_length(tmp_path):
    rng = np.random.default_rng(0)

    def result(n):
        length = rng.uniform(0.4, 0.7, n)
        rows = [
            {"length": float(L), "coverage_height_aware": float(c), "coverage_projected": float(c) * 0.9}
            for L, c in zip(length, 1 - 0.3 * rng.random(n), strict=True)
        ]
        return {"n_cloths": n, "per_cloth": rows}

    path = F.coverage_vs_length({"full": result(40), "single-length": result(2)}, tmp_path / "cov.png")
    _check_png(path)


def test_coverage_vs_material(tmp_path):
    rng = np.random.default_rng(1)

    def result(n):
        rows = [
            {
                "areal_density": float(rng.uniform(0.06, 0.45)),
                "shear_compliance": float(10 ** rng.uniform(-2.7, -2)),
                "bend_compliance": float(10 ** rng.uniform(-0.7, 0.7)),
                "coverage_height_aware": float(1 - 0.3 * rng.random()),
            }
            for _ in range(n)
        ]
        return {"n_cloths": n, "per_cloth": rows}

    path = F.coverage_vs_material({"full": result(60), "oracle": result(3)}, tmp_path / "mat.png")
    _check_png(path)
    with pytest.raises(ValueError, match="results is empty"):
        F.coverage_vs_material({}, tmp_path / "none.png")

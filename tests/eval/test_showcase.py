"""The main job's report shows the shipped policy's fling when its own run flings none (issue 32 item 5)."""

import dataclasses

import torch

from clothfling.eval import evaluate
from clothfling.eval.showcase import showcase_lines
from clothfling.presets import train_preset
from clothfling.rl.checkpoint import save_config
from clothfling.task.env import FlingEnv


def _run(path, cfg):
    path.mkdir(parents=True)
    save_config(path, cfg)
    return path


def test_the_shipped_fling_is_shown_only_when_it_applies(tmp_path, monkeypatch):
    cfg = train_preset("ci")
    own, shipped = _run(tmp_path / "own", cfg), _run(tmp_path / "shipped", cfg)
    other = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, limits="velocity"))
    elsewhere = _run(tmp_path / "other", other)

    def recorded(run_cfg, run_dir):  # a real recorded ci episode; its fling flag set for the test
        env = FlingEnv(dataclasses.replace(run_cfg.env, num_envs=4, probe_mode="once"))
        env.record_every = 10
        env.step(torch.zeros(4, 55))
        env.last.fling[:2] = True
        return env

    monkeypatch.setattr(evaluate, "record_rollout", recorded)
    assert showcase_lines(tmp_path, own, shipped, 0.25, video=False) == []  # the run flings itself
    assert showcase_lines(tmp_path, own, elsewhere, 0.0, video=False) == []  # another physics
    assert showcase_lines(tmp_path, own, own, 0.0, video=False) == []  # the shipped run itself
    assert showcase_lines(tmp_path, own, tmp_path / "missing", 0.0, video=False) == []
    lines = showcase_lines(tmp_path, own, shipped, 0.0, video=False)
    assert "not this run's" in lines[0] and "fling flag on 2 of 4" in lines[1]
    assert (tmp_path / "showcase_fig3.png").stat().st_size > 10_000

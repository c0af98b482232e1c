"""Poisoned simulations are counted, not fatal: NaN positions and huge velocities written into random envs'
cloth state mid-training (through the backend's zero-copy views, ``support.poison``) give those envs the
divergence penalty and a reset; metrics.csv counts them per iteration; repeat offenders are named."""

from __future__ import annotations

import csv
import dataclasses
import json

import pytest
import torch

from clothfling.presets import env_preset, train_preset
from clothfling.rl.checkpoint import load_checkpoint
from clothfling.rl.runlog import DIVERGENCE_NAME, REPEAT_DIVERGENCE
from clothfling.rl.train import train
from support.poison import poison, poison_hook

ITERATIONS = 3


def _recording(rate: float, seed: int, seen: list):
    """An env_hook that poisons the cloth and records which envs each episode flagged as diverged."""

    def hook(env):
        seen.append(poison_hook(rate, seed)(env))
        step = env.step

        def recorded(actions):
            result = step(actions)
            seen.append(env.last.diverged.clone())
            return result

        env.step = recorded

    return hook


def test_poisoned_envs_are_penalised_reset_counted_and_reported(tmp_path, capsys):
    torch.set_num_threads(1)
    cfg = dataclasses.replace(train_preset("ci"), iterations=ITERATIONS)  # 4 envs, 1 episode each per it
    seen: list = []
    out = tmp_path / "run"
    train(cfg, out, progress=False, env_hook=_recording(0.003, 2, seen))
    cloth, flagged = seen[0], torch.stack(seen[1:])  # (iterations, E) bool
    per_episode = cloth.frame // ITERATIONS
    hit = torch.zeros_like(flagged)
    nan = torch.zeros_like(flagged)
    for frame, env, kind in cloth.log:
        hit[frame // per_episode, env] = True
        nan[frame // per_episode, env] |= kind == "nan"
    assert nan.any() and (hit & ~nan).any() and not hit.all()
    assert (flagged <= hit).all(), "an env that was not poisoned diverged: the resets leak"
    assert (nan <= flagged).all(), "a NaN-poisoned episode was not flagged"
    rewards_seen = flagged.sum().item()

    with (out / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [float(r["diverged/episodes"]) for r in rows] == flagged.sum(1).float().tolist()
    per_env = flagged.sum(0)
    report = json.loads((out / DIVERGENCE_NAME).read_text())
    assert report["counts"] == {str(e): int(n) for e, n in enumerate(per_env.tolist()) if n}
    repeated = [e for e, n in enumerate(per_env.tolist()) if n >= REPEAT_DIVERGENCE]
    assert [r["env"] for r in report["repeated"]] == repeated
    err = capsys.readouterr().err
    for e in repeated:
        assert f"env {e} (cloth length" in err and f"diverged {REPEAT_DIVERGENCE} times" in err
    data = load_checkpoint(out / f"model_{ITERATIONS - 1}.pt", "cpu")
    assert all(torch.isfinite(v).all() for v in data["actor_state_dict"].values())
    assert torch.equal(data["clothfling"]["divergence"], per_env) and rewards_seen > 0


@pytest.mark.parametrize("path", [{"cpu_impl": "numba"}, {"cpu_impl": "warp"}, {"xpbd_kernel": "block"}])
def test_huge_velocity_on_resting_cloth_is_flagged(path):
    """Found by the campaign: v = 1e4 m/s written into a cloth lying on the ground went unflagged, because
    the frame's drag and ground contact absorbed it (9 m/s after the frame) before the guard looked. The
    backends now guard the incoming state as well, on every CPU path."""
    from clothfling.task.env import FlingEnv

    cfg = env_preset("ci")
    env = FlingEnv(dataclasses.replace(cfg, num_envs=2, sim=dataclasses.replace(cfg.sim, **path)))
    cloth, grasp = env.cloth, env.cloth.snapshot().grasp_w
    cloth.set_grasped(torch.zeros(2, 2, dtype=torch.bool))
    for _ in range(100):
        cloth.step(grasp)
    x1 = cloth.positions()[1].clone()
    poison(cloth, torch.tensor([1]), "speed")
    cloth.step(grasp)
    assert cloth.diverged().tolist() == [False, True]
    assert torch.equal(cloth.positions()[1], x1)  # frozen before it was integrated
    assert float(cloth.velocities()[1].abs().max()) == 0.0  # the guard clears a flagged env's velocities

"""The named physics (issue 32 item 2): the air model and the limits modes are typed choices, in the CLI,
in config.json and in every eval result; the limits curriculum relaxes only training."""

import dataclasses
import json
from pathlib import Path

import pytest
import torch

from clothfling.cli.run import _resolved
from clothfling.config import ClothCfg, ConfigError, EnvCfg, TrainCfg
from clothfling.presets import train_preset
from clothfling.rl.checkpoint import config_json, load_config, parse_config
from clothfling.rl.train import scheduled_speedup
from clothfling.robot import retime as lim
from clothfling.task.env import FlingEnv

LENGTHS = torch.tensor([0.5, 0.65], dtype=torch.float64)


def test_air_is_a_typed_choice_and_off_exerts_no_force():
    assert ClothCfg().air == "drag-lift"  # the cloth's own default keeps every physics result
    assert ClothCfg(air="off").air_coefficients() == (0.0, 0.0)
    assert ClothCfg().air_coefficients() == pytest.approx((0.5 * 1.2 * 1.2, 0.5 * 1.2 * 0.3))
    with pytest.raises(ConfigError, match=r"cloth\.air"):
        ClothCfg(air="wind")


def test_the_paper_presets_fly_without_air_and_old_runs_load_with_it():
    for name in ("ci", "quick", "fling", "paper"):
        assert train_preset(name).env.cloth.air == "off"
    assert train_preset("variety").env.cloth.air == "drag-lift"
    data = json.loads(config_json(train_preset("ci")))
    del data["env"]["cloth"]["air"]  # a run folder saved before the field existed
    assert parse_config(json.dumps(data)).env.cloth.air == "drag-lift"
    assert load_config(Path("policies/with-air/full")).env.cloth.air == "drag-lift"
    cfg = _resolved("ci", "full", air="drag-lift", limits="velocity")  # clothfling train --air --limits
    assert (cfg.env.cloth.air, cfg.env.limits) == ("drag-lift", "velocity")
    assert '"air": "drag-lift"' in config_json(cfg)


def test_velocity_mode_slows_for_velocity_alone():
    """The zero action breaks the Panda's velocity (2.9x) and acceleration (7.6x) limits: ``velocity``
    slows it until q-dot fits, which leaves q-double-dot over, and less than ``time-scale`` does."""
    out = {}
    for mode in ("time-scale", "velocity"):
        env = FlingEnv(dataclasses.replace(train_preset("ci").env, num_envs=2, limits=mode), lengths=LENGTHS)
        env.step(torch.zeros(2, 55))
        out[mode] = env.last
    full, vel = out["time-scale"], out["velocity"]
    assert bool(lim.within_limits(full.executed).all())
    assert bool((vel.executed.qd_ratio <= 1.0).all()) and bool((vel.executed.q_excess <= 1e-9).all())
    assert bool((vel.executed.qdd_ratio > 1.0).any())
    assert bool((vel.time_scale < full.time_scale).all()) and bool((vel.time_scale > 1.0).all())


def test_a_speedup_slows_less_and_the_curriculum_ends_at_the_true_limits():
    scales = []
    for speedup in (1.0, 2.0):
        env_cfg = dataclasses.replace(train_preset("ci").env, num_envs=2, limits_speedup=speedup)
        env = FlingEnv(env_cfg, lengths=LENGTHS)
        env.step(torch.zeros(2, 55))
        scales.append(env.last.time_scale)
    assert bool((scales[1] < scales[0]).all())
    cfg = dataclasses.replace(
        train_preset("ci"), iterations=10, limits_curriculum_start=3.0, limits_curriculum_iterations=4
    )
    assert [scheduled_speedup(cfg, it) for it in (0, 2, 4, 9)] == [3.0, 2.0, 1.0, 1.0]
    assert scheduled_speedup(train_preset("ci"), 0) == 1.0  # off: the env's own
    with pytest.raises(ConfigError, match=r"limits_curriculum_iterations"):
        TrainCfg(env=EnvCfg(num_envs=4), iterations=5, limits_curriculum_start=2.0)
    with pytest.raises(ConfigError, match=r"env\.limits_speedup"):
        EnvCfg(limits_speedup=0.5)


def test_every_eval_records_its_physics(tmp_path):
    from clothfling.config import EvalCfg
    from clothfling.eval.evaluate import evaluate
    from clothfling.eval.results import write_results
    from clothfling.rl.checkpoint import save_config

    run = tmp_path / "run"
    run.mkdir()
    save_config(run, train_preset("ci"))
    result = evaluate(run, EvalCfg(n_cloths=2, batch_envs=2), untrained=True)
    assert result["physics"] == {"air": "off", "limits": "time-scale", "robot": "panda"}
    write_results(result, tmp_path / "eval.json")
    assert "Physics: air `off`, limits `time-scale`, robot `panda`" in (tmp_path / "eval.md").read_text()

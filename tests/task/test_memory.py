"""A batch that cannot fit is refused before anything is made (issue 35 item 3)."""

import dataclasses

import pytest

from clothfling.cli import main
from clothfling.config import ConfigError
from clothfling.presets import env_preset
from clothfling.task.env import FlingEnv
from clothfling.task.memory import bytes_per_env, check_fits


def test_the_estimate_grows_with_particles_pairs_and_frames():
    cfg = env_preset("quick")
    base = bytes_per_env(cfg)
    finer = dataclasses.replace(cfg, cloth=dataclasses.replace(cfg.cloth, spacing=cfg.cloth.spacing / 2))
    longer = dataclasses.replace(cfg, episode_s=cfg.episode_s * 2)
    assert bytes_per_env(finer) - base > 400_000  # 4x the particles (21 x 21 -> 41 x 41)
    assert bytes_per_env(longer) > base
    check_fits(cfg, available=base * cfg.num_envs)  # exactly enough: no error
    with pytest.raises(ConfigError, match=r"needs ~.* GiB .* at most 31 envs fit"):
        check_fits(cfg, available=base * 31 + 1)


def test_a_million_envs_are_refused_with_the_estimate_and_leave_nothing(tmp_path, capsys):
    out = tmp_path / "big"
    assert main(["train", "--preset", "quick", "--envs", "1000000", "--out", str(out)]) == 2
    line = capsys.readouterr().err.strip()
    assert "env.num_envs = 1000000 needs ~" in line and "envs fit" in line and len(line.splitlines()) == 1
    assert not out.exists()
    with pytest.raises(ConfigError, match="env.num_envs = 1000000 needs"):
        FlingEnv(dataclasses.replace(env_preset("quick"), num_envs=1_000_000))

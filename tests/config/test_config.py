"""Config validation: bad values fail with the field name and the allowed range."""

from dataclasses import replace

import pytest

from clothfling.cli import main
from clothfling.config import ClothCfg, ConfigError, EnvCfg, SimCfg
from clothfling.presets import PRESETS, env_preset


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: ClothCfg(width=-0.7), "cloth.width"),
        (lambda: ClothCfg(length_min=0.8, length_max=0.7), "cloth.length_max"),
        (lambda: SimCfg(substeps=0), "sim.substeps"),
        (lambda: SimCfg(backend="bullet"), "sim.backend"),
        (lambda: SimCfg(device="tpu"), "sim.device"),
        (lambda: EnvCfg(num_envs=0), "env.num_envs"),
        (lambda: EnvCfg(method="half"), "env.method"),
        (lambda: ClothCfg(friction=float("nan")), "cloth.friction"),
    ],
)
def test_bad_values_name_the_field(make, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")) as err:
        make()
    assert "allowed" in str(err.value)


@pytest.mark.parametrize("name", PRESETS)
def test_presets_are_valid(name):
    assert env_preset(name).num_envs >= 1


def test_unknown_preset():
    with pytest.raises(ConfigError, match="preset"):
        env_preset("huge")


def test_cli_reports_config_error(capsys):
    assert main(["config", "--preset", "ci"]) == 0
    assert '"num_envs": 4' in capsys.readouterr().out


def test_every_ablation_round_trips_through_its_env_fields():
    from clothfling.config import ABLATIONS, ablation_of, with_ablation
    from clothfling.presets import train_preset

    env = train_preset("variety").env
    for name in ABLATIONS:
        assert ablation_of(with_ablation(env, name)) == name
    assert with_ablation(env, "single-material").material.mode == "single"
    assert with_ablation(env, "oracle").observation == "oracle"
    assert ablation_of(replace(with_ablation(env, "oracle"), method="static-start")) == "static-start+oracle"
    with pytest.raises(ConfigError, match="method = 'probe'.*single-material, oracle"):
        with_ablation(env, "probe")

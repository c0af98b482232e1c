"""Every TrainCfg field on the command line (issue 34 item 1): nested flags, ``--config FILE``, help text."""

import json

import pytest

from clothfling.cli import main
from clothfling.presets import train_preset


def _config(capsys, *args) -> dict:
    assert main(["config", "--preset", "ci", *args]) == 0
    return json.loads(capsys.readouterr().out)


def test_nested_flags_set_their_fields(capsys):
    cfg = _config(
        capsys,
        "--env.cloth.drag", "0.5", "--ppo.learning-rate=1e-3", "--env.limits", "velocity",
        "--ppo.hidden-dims", "64", "32", "--save-every", "7", "--ppo.obs-normalization", "false",
    )  # fmt: skip
    assert cfg["env"]["cloth"]["drag"] == 0.5
    assert cfg["ppo"]["learning_rate"] == 1e-3
    assert cfg["env"]["limits"] == "velocity"
    assert cfg["ppo"]["hidden_dims"] == [64, 32]
    assert cfg["save_every"] == 7 and cfg["ppo"]["obs_normalization"] is False
    untouched = json.loads(json.dumps(__import__("dataclasses").asdict(train_preset("ci", "full"))))
    assert cfg["env"]["cloth"]["stretch_compliance"] == untouched["env"]["cloth"]["stretch_compliance"]


def test_shortcut_flags_still_win(capsys):
    cfg = _config(capsys, "--env.num-envs", "6", "--air", "drag-lift", "--env.cloth.air", "off")
    assert cfg["env"]["num_envs"] == 6
    assert cfg["env"]["cloth"]["air"] == "drag-lift"  # --air is applied after the field flags


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (["--env.cloth.drag", "x"], "--env.cloth.drag = 'x' has the wrong type"),
        (["--env.cloth.dragg", "1"], "--env.cloth.dragg"),
        (["--env.limits", "fast"], "env.limits = 'fast' is not allowed"),
        (["--env.cloth.drag", "-1"], "cloth.drag = -1.0 is out of range"),
        (["--ppo.learning-rate", "1", "2"], "--ppo.learning_rate takes one value"),
        (["--ppo.obs-normalization", "maybe"], "expected true or false"),
        (["--config"], "--config takes one file"),
    ],
)
def test_bad_field_flag_is_one_line_naming_it(capsys, args, named):
    assert main(["config", "--preset", "ci", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert named in err and len(err.splitlines()) == 1, err


def test_config_file_round_trips_and_overrides(capsys, tmp_path):
    full = _config(capsys, "--env.cloth.drag", "0.25")
    path = tmp_path / "config.json"
    path.write_text(json.dumps(full))
    assert main(["config", "--preset", "paper", "--config", str(path)]) == 0  # the file wins whole
    assert json.loads(capsys.readouterr().out) == full
    part = tmp_path / "part.json"
    part.write_text(json.dumps({"ppo": {"learning_rate": 0.002}, "save_every": 3}))
    cfg = _config(capsys, "--config", str(part), "--save-every", "9")
    assert cfg["ppo"]["learning_rate"] == 0.002 and cfg["save_every"] == 9  # flags after the file
    part.write_text(json.dumps({"ppo": {"learning_rte": 1}}))
    assert main(["config", "--config", str(part)]) == 2
    assert "ppo.learning_rte" in capsys.readouterr().err


def test_train_records_flags_and_resume_refuses_them(capsys, tmp_path):
    out = tmp_path / "run"
    args = ["train", "--preset", "ci", "--iterations", "1", "--no-progress", "--out", str(out)]
    assert main([*args, "--env.cloth.drag", "0", "--ppo.learning-rate", "1e-3"]) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["env"]["cloth"]["drag"] == 0.0 and cfg["ppo"]["learning_rate"] == 1e-3
    capsys.readouterr()
    assert main(["train", "--resume", str(out), "--ppo.learning-rate", "1e-2"]) == 2
    assert "--resume keeps the run's saved config" in capsys.readouterr().err


def test_help_lists_fields_with_their_docstrings(capsys):
    with pytest.raises(SystemExit) as done:
        main(["train", "--preset", "fling", "--help"])
    assert done.value.code == 0
    text = capsys.readouterr().out
    assert "--ppo.learning-rate FLOAT" in text and "--env.cloth.air {off,drag-lift}" in text
    assert "Checkpoint interval [iterations]" in text  # TrainCfg.save_every's docstring


def test_presets_and_methods_come_from_one_registry(capsys):
    from typing import get_args

    from clothfling.cli.run import MethodName, PresetName
    from clothfling.config import ABLATION_NOTES
    from clothfling.presets import REGISTRY

    assert get_args(PresetName) == tuple(REGISTRY) and get_args(MethodName) == tuple(ABLATION_NOTES)
    assert main(["config", "--list"]) == 0
    text = capsys.readouterr().out
    rows = [line.split(maxsplit=1) for line in text.splitlines()]
    for name, preset in REGISTRY.items():
        assert [name, preset.description] in rows, name
    assert all(name in text for name in ABLATION_NOTES)


def test_an_older_runs_config_is_taken_whole_with_the_defaults_that_reproduce_it(capsys, tmp_path):
    """A config.json saved before the ADDED_FIELDS existed re-makes that run: its missing fields get
    the defaults it flew with (air drag-lift), not the preset's (the quick preset flies without air)."""
    from clothfling.config.io import ADDED_FIELDS, config_json, parse_config

    old = _config(capsys)
    for name in ADDED_FIELDS:
        *parents, leaf = name.split(".")
        node = old
        for key in parents:
            node = node[key]
        node.pop(leaf)
    path = tmp_path / "config.json"
    path.write_text(json.dumps(old))
    assert main(["config", "--preset", "quick", "--config", str(path)]) == 0
    made = json.loads(capsys.readouterr().out)
    assert made == json.loads(config_json(parse_config(path.read_text(), str(path))))
    assert made["env"]["cloth"]["air"] == "drag-lift" != train_preset("quick").env.cloth.air

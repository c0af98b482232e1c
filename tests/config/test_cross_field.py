"""Cross-field checks (``config.cross``): a field another makes moot is refused when named on the command
line as a knob of a feature that is off, warned about otherwise, and the defaults never fire."""

import dataclasses
import functools
import warnings
from pathlib import Path

import pytest

from clothfling.cli import main
from clothfling.config import ABLATIONS, ConfigError, ConfigWarning, TrainCfg, check_pairs
from clothfling.config.cross import PAIRS, moot_pairs, named_fields
from clothfling.config.io import config_file, config_json, parse_config, with_overrides
from clothfling.presets import PRESETS, train_preset

ROOT = Path(__file__).parents[2]
COMMITTED = sorted(ROOT.glob("policies/**/config.json"))

CASES = [  # (overrides, the field they make moot, the field that makes it so, refused when named)
    ({"env": {"sim": {"backend": "vbd", "cpu_impl": "numba"}}}, "env.sim.cpu_impl", "env.sim.backend", True),
    ({"env": {"sim": {"backend": "vbd", "substeps": 32}}}, "env.sim.substeps", "env.sim.backend", True),
    (
        {"env": {"sim": {"xpbd_kernel": "block", "cpu_impl": "warp"}}},
        "env.sim.cpu_impl",
        "env.sim.xpbd_kernel",
        True,
    ),
    ({"env": {"sim": {"device": "cuda", "cpu_impl": "numba"}}}, "env.sim.cpu_impl", "env.sim.device", True),
    ({"env": {"sim": {"vbd_iterations": 3}}}, "env.sim.vbd_iterations", "env.sim.backend", True),
    ({"env": {"resample_every": 10}}, "env.resample_every", "env.probe_mode", True),
    ({"curriculum_iterations": 10}, "curriculum_iterations", "curriculum_front", True),
    ({"limits_curriculum_iterations": 10}, "limits_curriculum_iterations", "limits_curriculum_start", True),
    ({"ppo": {"schedule": "fixed", "desired_kl": 0.02}}, "ppo.desired_kl", "ppo.schedule", True),
    ({"env": {"cloth": {"air": "off", "drag": 0.8}}}, "env.cloth.drag", "env.cloth.air", False),
    ({"env": {"limits": "off", "max_time_scale": 3.0}}, "env.max_time_scale", "env.limits", False),
    ({"env": {"limits": "off", "limits_speedup": 2.0}}, "env.limits_speedup", "env.limits", False),
    (
        {"env": {"limits": "off"}, "limits_curriculum_start": 3.0, "limits_curriculum_iterations": 10},
        "limits_curriculum_start",
        "env.limits",
        False,
    ),
    (
        {"env": {"material": {"ranges": {"damping": [0.1, 0.2]}}}},
        "env.material.ranges.damping",
        "env.material.mode",
        False,
    ),
]


def _get(cfg, dotted: str):
    return functools.reduce(getattr, dotted.split("."), cfg)


def test_every_pair_names_two_leaf_fields():
    cfg = TrainCfg()
    for pair in PAIRS:
        for name in (pair.field, pair.other):
            assert not dataclasses.is_dataclass(_get(cfg, name)), name


@pytest.mark.parametrize("method", ABLATIONS)
@pytest.mark.parametrize("preset", PRESETS)
def test_no_preset_fires(preset, method):
    assert moot_pairs(train_preset(preset, method)) == []


def test_every_committed_config_loads_with_no_warning_and_no_error():
    assert len(COMMITTED) > 10  # policies/ holds the shipped and research runs
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a ConfigWarning, or any other, fails here
        for path in COMMITTED:
            text = path.read_text()
            cfg = parse_config(text, str(path))
            assert config_file(text, TrainCfg(), str(path)) == cfg
            assert moot_pairs(cfg) == [], path


@pytest.mark.parametrize(("over", "field", "other", "refused"), CASES, ids=[c[1] for c in CASES])
def test_a_named_moot_field_is_refused_or_warned_naming_both(over, field, other, refused):
    cfg = with_overrides(TrainCfg(), over)
    if refused:
        with pytest.raises(ConfigError) as err:
            check_pairs(cfg, named_fields(over))
        line = str(err.value)
    else:
        with pytest.warns(ConfigWarning) as caught:
            check_pairs(cfg, named_fields(over))
        line = str(caught[0].message)
    assert line.startswith(f"{field} = ") and f" has no effect with {other} = " in line and "\n" not in line


@pytest.mark.parametrize(("over", "field", "other", "refused"), CASES, ids=[c[1] for c in CASES])
def test_a_saved_run_with_a_moot_field_loads_with_a_warning(over, field, other, refused):
    cfg = with_overrides(TrainCfg(), over)
    fired = {p.field for p, _ in moot_pairs(cfg)}
    if _get(cfg, field) == _get(TrainCfg(), field):  # a default (cpu_impl numba) fires only when named
        assert field not in fired
        return
    with pytest.warns(ConfigWarning, match=f"^{field} = .* has no effect with {other} = "):
        assert parse_config(config_json(cfg)) == cfg


def test_a_warning_is_given_once():
    cfg = with_overrides(TrainCfg(), {"env": {"cloth": {"air": "off", "drag": 0.8}}})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")  # Python's own: once per message and place
        check_pairs(cfg)
        check_pairs(cfg)
    assert [str(w.message) for w in caught if w.category is ConfigWarning] == [
        "env.cloth.drag = 0.8 has no effect with env.cloth.air = 'off' (no aerodynamic force is computed)"
    ]


def test_the_cli_refuses_a_named_moot_field_in_one_line(capsys):
    assert main(["config", "--preset", "quick", "--ppo.desired-kl", "0.02"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("clothfling: error: ppo.desired_kl = 0.02 has no effect")
    assert "ppo.schedule = 'fixed'" in err


def test_the_cli_warns_in_one_line_after_its_shortcut_flags(capsys):
    assert main(["config", "--preset", "quick", "--env.cloth.drag", "0.8"]) == 0
    err = capsys.readouterr().err
    assert err == (
        "clothfling: warning: env.cloth.drag = 0.8 has no effect with env.cloth.air = 'off' "
        "(no aerodynamic force is computed)\n"
    )
    assert main(["config", "--preset", "quick", "--env.cloth.drag", "0.8", "--air", "drag-lift"]) == 0
    assert capsys.readouterr().err == ""  # the --air shortcut is in before the check


def test_the_cli_checks_what_a_shortcut_made_moot(capsys):
    args = ["config", "--preset", "quick", "--env.max-time-scale", "3", "--limits", "off"]
    assert main(args) == 0
    assert "env.max_time_scale = 3.0 has no effect with env.limits = 'off'" in capsys.readouterr().err

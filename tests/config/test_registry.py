"""One registry of presets and methods: the configs it builds are the ones from before it, and the CLI's
choices and help, ``clothfling config --list`` and the docs tables all read it."""

import dataclasses
import json
import re
import subprocess
import sys
from pathlib import Path
from typing import get_args

import pytest

from clothfling.cli import main
from clothfling.config import ABLATIONS, METHOD_REGISTRY, METHODS, ConfigError, EnvCfg, Method, with_ablation
from clothfling.presets import PRESETS, REGISTRIES, REGISTRY, env_preset, train_preset

BEFORE = json.loads(Path(__file__).with_name("presets_before.json").read_text())
"""Every preset's ``asdict`` and each method's changes to it, captured before the registry rework."""
DOCS = Path(__file__).parents[2] / "docs" / "reproduction.md"


def _plain(cfg) -> dict:
    """``asdict`` as JSON reads it back (tuples as lists), as the fixture holds it."""
    return json.loads(json.dumps(dataclasses.asdict(cfg)))


def _flat(tree: dict, prefix: str = "") -> dict:
    """Dotted leaf -> value."""
    out = {}
    for key, value in tree.items():
        out.update(_flat(value, f"{prefix}{key}.") if isinstance(value, dict) else {prefix + key: value})
    return out


def test_every_preset_and_method_builds_the_config_it_built_before():
    assert set(PRESETS) == set(BEFORE["presets"]) and set(ABLATIONS) == set(BEFORE["methods"]["ci"])
    for preset in PRESETS:
        before = BEFORE["presets"][preset]
        assert _plain(train_preset(preset)) == before, preset
        assert _plain(env_preset(preset)) == before["env"], preset
        for method in ABLATIONS:
            expected = _flat(before) | BEFORE["methods"][preset][method]
            assert _flat(_plain(train_preset(preset, method))) == expected, (preset, method)


def test_the_paper_methods_come_first_and_are_env_methods():
    assert ABLATIONS[: len(METHODS)] == METHODS == get_args(Method)


@pytest.mark.parametrize(
    ("call", "line"),
    [
        (lambda: train_preset("nope"), "preset = 'nope' is not allowed; choose one of " + ", ".join(PRESETS)),
        (
            lambda: train_preset("ci", "nope"),
            "method = 'nope' is not allowed; choose one of " + ", ".join(ABLATIONS),
        ),
        (lambda: with_ablation(EnvCfg(), "nope"), "method = 'nope' is not allowed; choose one of "),
    ],
)
def test_an_unknown_name_is_one_line_naming_the_field_and_the_names(call, line):
    with pytest.raises(ConfigError) as err:
        call()
    assert str(err.value).startswith(line) and "\n" not in str(err.value)


@pytest.mark.parametrize(("flag", "names"), [("--preset", PRESETS), ("--method", ABLATIONS)])
def test_the_cli_refuses_an_unknown_name_in_one_line(flag, names, capsys):
    assert main(["config", flag, "nope"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and flag in err and ", ".join(names) in err


def test_cli_choices_and_help_lines_come_from_the_registry(capsys, monkeypatch):
    from clothfling.cli.run import MethodName, PresetName

    assert get_args(PresetName) == tuple(REGISTRY) and get_args(MethodName) == tuple(METHOD_REGISTRY)
    monkeypatch.setenv("COLUMNS", "2000")  # one line per flag's help, so a description is not wrapped
    for sub in ("train", "config", "reproduce"):
        with pytest.raises(SystemExit):
            main([sub, "--help"])
        text = capsys.readouterr().out
        for entries in REGISTRIES.values():
            assert all(f"{name} ({entry.description})" in text for name, entry in entries.items()), sub


def test_config_list_prints_every_name_with_its_line(capsys):
    assert main(["config", "--list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    expected = []
    for title, entries in REGISTRIES.items():
        expected.append(f"{title}:")
        expected += [(name, entry.description) for name, entry in entries.items()]
    assert len(lines) == len(expected)
    for line, want in zip(lines, expected, strict=True):
        if isinstance(want, str):
            assert line == want
        else:
            assert line.split(maxsplit=1) == list(want)


def test_help_and_list_import_no_torch():
    """``--help`` and ``config --list`` read the registry only: the heavy libraries stay unloaded."""
    code = (
        "import sys; from clothfling.cli import main\n"
        "try: main(sys.argv[1:])\nexcept SystemExit: pass\n"
        "print(sorted(m for m in ('torch', 'warp', 'numba', 'rsl_rl', 'newton') if m in sys.modules))"
    )
    for args, allowed in ((["train", "--help"], "[]"), (["config", "--list"], "['warp']")):
        r = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        assert r.stdout.splitlines()[-1] == allowed, args  # warp: the CLI quiets it before any command


def _table(text: str, first: str) -> list[list[str]]:
    """The body rows of the Markdown table whose header starts with ``| first |``, cells stripped."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"| {first} |"))
    rows = []
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        rows.append([cell.strip() for cell in line.strip("|").split("|")])
    return rows


def _name(cell: str) -> str:
    return cell.strip("`")


def test_docs_preset_table_is_the_registry():
    rows = _table(DOCS.read_text(), "preset")
    assert [_name(r[0]) for r in rows] == list(REGISTRY)
    for name, description, envs_steps, ppo, iterations, air, limits in rows:
        cfg = train_preset(_name(name))
        assert description == REGISTRY[_name(name)].description, name
        assert envs_steps == f"{cfg.env.num_envs} × {cfg.ppo.num_steps_per_env}", name
        epochs, batches = map(int, re.match(r"(\d+) epochs × (\d+) mini-batches", ppo).groups())
        assert (epochs, batches) == (cfg.ppo.num_learning_epochs, cfg.ppo.num_mini_batches), name
        assert int(iterations.replace(",", "")) == cfg.iterations, name
        assert air == cfg.env.cloth.air and limits == cfg.env.limits, name


def _assignments(cell: str) -> dict:
    """``env.method = "static-start"``, ... -> {"method": "static-start"} (EnvCfg-relative); nothing -> {}."""
    pairs = re.findall(r"`env\.([\w.]+) = (\"[^\"]*\"|[^`]+)`", cell)
    return {field: json.loads(value) for field, value in pairs}


def test_docs_method_table_is_the_registry():
    rows = _table(DOCS.read_text(), "method")
    assert [_name(r[0]) for r in rows] == list(METHOD_REGISTRY)
    base = _flat(_plain(EnvCfg()))
    for name, description, sets in rows:
        assert description == METHOD_REGISTRY[_name(name)].description, name
        built = _flat(_plain(with_ablation(EnvCfg(), _name(name))))
        assert {k: v for k, v in built.items() if v != base[k]} == _assignments(sets), name

"""The one ``clothfling`` command: every subcommand has help, bad flags fail clearly, plot-motion draws."""

import pytest

from clothfling.cli import SUBCOMMANDS, main


@pytest.mark.parametrize("name", sorted(SUBCOMMANDS))
def test_every_subcommand_explains_itself(name, capsys):
    with pytest.raises(SystemExit) as err:
        main([name, "--help"])
    assert err.value.code == 0
    assert len(capsys.readouterr().out) > 200


def test_bad_override_names_the_field(capsys, tmp_path):
    assert main(["train", "--preset", "ci", "--envs", "0", "--out", str(tmp_path / "r")]) == 2
    assert "env.num_envs" in capsys.readouterr().err


def test_plot_motion_writes_png(tmp_path):
    out = tmp_path / "motion.png"
    assert main(["plot-motion", "--out", str(out), "--action-seed", "1"]) == 0
    assert out.stat().st_size > 10_000


@pytest.mark.parametrize("verbose", [False, True])
def test_warp_start_up_output_only_with_verbose(verbose):
    """Warp's banner (and its module-load lines) would bury a one-line error: shown only with --verbose."""
    import subprocess
    import sys

    code = "import sys; from clothfling.cli import main; main(sys.argv[1:]); import warp as wp; wp.init()"
    args = [sys.executable, "-c", code, *(["--verbose"] if verbose else []), "config", "--preset", "ci"]
    r = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert ("Warp " in r.stdout and "initialized" in r.stdout) == verbose, r.stdout[-500:]
    assert '"num_envs": 4' in r.stdout


def test_eval_never_replaces_an_eval_json_unasked(tmp_path, capsys):
    """The shipped 500-cloth eval.json must survive a casual ``clothfling eval``: refused, bytes unchanged."""
    import hashlib

    from clothfling.presets import train_preset
    from clothfling.rl.checkpoint import save_config

    run = tmp_path / "run"
    run.mkdir()
    save_config(run, train_preset("ci"))
    path = run / "eval_untrained.json"
    path.write_text('{"kept": true}')
    before = hashlib.sha256(path.read_bytes()).hexdigest()
    assert main(["eval", str(run), "--untrained", "--cloths", "1", "--no-progress"]) == 2
    assert "exists; pass --force" in capsys.readouterr().err
    assert hashlib.sha256(path.read_bytes()).hexdigest() == before
    assert main(["eval", str(run), "--untrained", "--cloths", "1", "--no-progress", "--force"]) == 0
    assert "kept" not in path.read_text() and '"env_sha256"' in path.read_text()


def test_reproduce_applies_every_method_to_the_preset_itself(monkeypatch, tmp_path):
    """A first ablation's changes (single-material's fixed material) must not outlive it: each method's
    run is the preset's full config with that method applied, whatever the order of --methods."""
    from clothfling.eval import reproduce as rep
    from clothfling.presets import train_preset

    seen = {}
    monkeypatch.setattr(rep, "reproduce", lambda cfg, methods, *a, **k: seen.update(cfg=cfg) or tmp_path)
    methods = ["--methods", "single-material", "full"]
    argv = ["reproduce", "--preset", "variety", *methods, "--out", str(tmp_path)]
    assert main(argv) == 0
    full = rep.cfg_for(seen["cfg"], "full").env
    assert full.material == train_preset("variety").env.material
    assert rep.cfg_for(seen["cfg"], "single-material").env.material != full.material

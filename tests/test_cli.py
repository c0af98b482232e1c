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

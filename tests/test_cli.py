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

"""A planned chaos kill always lands: a command that finished before its kill was due is a miss, its
folder is put back as the command found it, and the kill is drawn again before the shortest duration
seen (``scripts/chaos.py``). Before, a miss ended the job with fewer kills than planned: on a machine
faster than the one the windows were set on, ``reproduce`` finished after 3 of its 6 kills.

The commands here are tiny Python programs (launched like the CLI, in their own process group), so the
test checks the scheduling in seconds, not the CLI.
"""

import random
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
import chaos  # noqa: E402

PROGRAM = """
import sys, time
from pathlib import Path
from clothfling.atomic import atomic_write_text
time.sleep(0.6)
n = len(list(Path('.').glob('out_*.txt')))
atomic_write_text(Path(f'out_{n}.txt'), 'done\\n')
"""


def _launch(args, root, log):
    return subprocess.Popen(
        [sys.executable, "-c", PROGRAM], cwd=root, stdout=log, stderr=log, start_new_session=True
    )


def test_a_kill_due_after_the_end_is_drawn_again_from_where_the_command_began(tmp_path, monkeypatch):
    monkeypatch.setattr(chaos, "_launch", _launch)
    job = chaos.Job("t", (chaos.Step(lambda root: ["x"], (30.0, 40.0)),))  # far past its 0.6 s
    done, checked, cut, redrawn = chaos.run_job(job, tmp_path / "t", 1, random.Random(0))
    assert redrawn == 1 and len(done) == 1 and done[0].mode == "instant" and checked == cut == 0
    # the missed run's out_0.txt was taken back with its folder; the last run wrote out_0.txt again
    assert sorted(p.name for p in (tmp_path / "t").iterdir()) == ["out_0.txt"]
    assert not (tmp_path / "t.before").exists()


def test_a_job_whose_kills_never_land_fails(tmp_path, monkeypatch):
    monkeypatch.setattr(chaos, "_launch", _launch)
    monkeypatch.setattr(chaos, "MAX_REDRAWS", 0)
    job = chaos.Job("t", (chaos.Step(lambda root: ["x"], (30.0, 40.0)),))
    with pytest.raises(chaos.ChaosError, match="planned kills missed"):
        chaos.run_job(job, tmp_path / "t", 1, random.Random(0))

"""A planned chaos kill always lands: a command that finished before its kill was due is a miss, its
folder is put back as the command found it, and the kill is drawn again before the shortest duration
seen (``scripts/chaos.py``). Before, a miss ended the job with fewer kills than planned: on a machine
faster than the one the windows were set on, ``reproduce`` finished after 3 of its 6 kills. Likewise a
write kill that fired after its file was renamed is survived but drawn again, so the planned write kills
all land inside writes, and a kill that came once the work was all on disk is a miss too.

The commands here are tiny Python programs (launched like the CLI, in their own process group) or a
scripted ``run_step``, so the tests check the scheduling in seconds, not the CLI.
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
    done, checked, cut, redrawn, late = chaos.run_job(job, tmp_path / "t", 1, random.Random(0))
    assert (
        redrawn == 1 and len(done) == 1 and done[0].mode == "instant" and checked == cut == 0 and late == []
    )
    # the missed run's out_0.txt was taken back with its folder; the last run wrote out_0.txt again
    assert sorted(p.name for p in (tmp_path / "t").iterdir()) == ["out_0.txt"]
    assert not (tmp_path / "t.before").exists()


def test_a_job_whose_kills_never_land_fails(tmp_path, monkeypatch):
    monkeypatch.setattr(chaos, "_launch", _launch)
    monkeypatch.setattr(chaos, "MAX_REDRAWS", 0)
    job = chaos.Job("t", (chaos.Step(lambda root: ["x"], (30.0, 40.0)),))
    with pytest.raises(chaos.ChaosError, match="planned kills missed"):
        chaos.run_job(job, tmp_path / "t", 1, random.Random(0))


def test_a_write_kill_after_the_rename_is_survived_but_not_counted(tmp_path, monkeypatch):
    """A write kill that fired after its file was renamed into place killed a command all the same (the
    tree is checked and the run goes on from it), but not inside a write: the next kill is again a write
    kill, so a job's planned write kills all land inside writes (the slow train test needs 3)."""
    modes, script = (
        [],
        iter(
            [
                (-9, chaos.Kill(-1, "instant", 1.0)),
                (-9, chaos.Kill(-1, "write", 2.0)),  # its temporary file was gone: after the rename
                (-9, chaos.Kill(-1, "write", 3.0, {"run/.model_3.pt.x.tmp": 10})),
                (0, None),
            ]
        ),
    )

    def run_step(args, root, mode, delay, lag=0.0):
        modes.append(mode)
        chaos._log(root).touch()  # the commands' log, which the job removes at its end
        code, kill = next(script)
        return code, kill, 1.0

    monkeypatch.setattr(chaos, "run_step", run_step)
    job = chaos.Job("t", (chaos.Step(lambda root: ["x"], (1.0, 2.0)),))
    done, checked, cut, redrawn, late = chaos.run_job(job, tmp_path / "t", 2, random.Random(0))
    assert modes == ["instant", "write", "write", None]
    assert [k.at_s for k in done] == [1.0, 3.0] and [k.at_s for k in late] == [2.0] and redrawn == 0


def test_a_kill_after_the_work_was_done_is_a_miss(tmp_path, monkeypatch):
    """A kill that lands once the command's work is all on disk (train killed in its exit, after its
    last checkpoint) interrupted nothing, and a resume of the finished run is refused as "nothing to
    train": it is a miss like a command that finished first (put back, drawn again before it)."""
    calls = []

    def run_step(args, root, mode, delay, lag=0.0):
        calls.append((mode, delay))
        chaos._log(root).touch()
        if len(calls) == 2:  # killed before the work was done
            return -9, chaos.Kill(-1, "instant", 0.5), 0.5
        (root / "model_1.pt").write_bytes(b"done")  # the work, on disk
        return (-9, chaos.Kill(-1, "instant", 1.0), 1.0) if len(calls) == 1 else (0, None, 2.0)

    monkeypatch.setattr(chaos, "run_step", run_step)
    monkeypatch.setattr(chaos, "check_tree", lambda root: (0, 0))  # the fake checkpoint is not one
    finished = lambda root: (root / "model_1.pt").is_file()  # noqa: E731
    job = chaos.Job("t", (chaos.Step(lambda root: ["x"], (1.0, 2.0), finished),))
    done, checked, cut, redrawn, late = chaos.run_job(job, tmp_path / "t", 1, random.Random(0))
    assert [m for m, _ in calls] == ["instant", "instant", None] and calls[1][1] <= 0.8
    assert redrawn == 1 and [k.at_s for k in done] == [0.5] and late == []
    assert (tmp_path / "t" / "model_1.pt").is_file()  # made again by the last, uninterrupted run

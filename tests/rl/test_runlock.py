"""One writer per run folder (issue 35 item 2): tested with two real processes, and a dead holder."""

import os
import subprocess
import sys
import time

from clothfling.cli import main
from clothfling.runlock import LOCK_NAME, holding


def _train(*args: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "clothfling.cli", "train", "--preset", "ci", "--no-progress", *args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_a_second_writer_is_refused_and_a_dead_ones_lock_is_taken_over(tmp_path, capsys):
    out = tmp_path / "run"
    first = _train("--iterations", "200", "--out", str(out))
    deadline = time.monotonic() + 300
    while not (out / "model_0.pt").exists():
        assert first.poll() is None and time.monotonic() < deadline, first.communicate()[1][-2000:]
        time.sleep(0.2)
    for args in (["--resume", str(out)], ["--out", str(out)]):  # a resume and a fresh run into it
        second = _train(*args)
        _, err = second.communicate(timeout=300)
        assert second.returncode == 2, err[-2000:]
        line = err.strip().splitlines()[-1]
        assert f"is being written by pid {first.pid} on this host" in line, line
    first.kill()  # SIGKILL: its lock stays behind
    first.wait()
    assert (out / LOCK_NAME).exists()
    done = max(int(p.stem.split("_")[1]) for p in out.glob("model_*.pt"))
    assert main(["train", "--resume", str(out), "--iterations", str(done + 2), "--no-progress"]) == 0
    assert f"left by pid {first.pid}, which is gone; taking it over" in capsys.readouterr().err
    assert not (out / LOCK_NAME).exists()  # released at the end


def test_a_lock_from_another_host_is_refused_with_how_to_clear_it(tmp_path):
    (tmp_path / LOCK_NAME).write_text('{"pid": 1, "host": "elsewhere", "started": "2026-12-22T00:00:00"}')
    try:
        with holding(tmp_path):
            raise AssertionError("a foreign lock was taken")
    except Exception as err:  # ConfigError
        assert "pid 1 on host elsewhere" in str(err) and f"delete {tmp_path / LOCK_NAME}" in str(err)
    assert os.path.exists(tmp_path / LOCK_NAME)

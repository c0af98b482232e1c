"""A kill inside ``export-policy`` leaves nothing a reader could take for a result, and the next export
of the same files clears what it left (issue 35 item 4; found by ``scripts/chaos.py``).

RSL-RL's exporters write in place, and torch's ONNX exporter puts the weights in a ``.data`` file beside
the model, so ``export-policy`` runs them in a temporary folder beside the target. That folder was named
``.<name>.<random>`` (not a temporary's name): a SIGKILL left it with a half ``policy.onnx`` and
``policy.onnx.data`` for good, and the chaos check stopped at a file of no known kind in it.
"""

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from clothfling.atomic import is_temporary, remove_temporaries, within_temporary
from clothfling.export import policy
from clothfling.presets import train_preset
from clothfling.rl.checkpoint import save_config

EXPORTER = """
import sys, time
from pathlib import Path
from clothfling.export.policy import _write_via

def export(folder, name):  # what torch's ONNX exporter does: the model, then its weights beside it
    (Path(folder) / name).write_bytes(b"model")
    with open(Path(folder) / f"{name}.data", "wb") as f:
        while True:
            f.write(b"weights" * 100); f.flush(); time.sleep(0.01)

_write_via(export, Path(sys.argv[1]), onnx_file=False)
"""


def test_a_kill_in_the_exporter_leaves_a_temporary_folder_only(tmp_path):
    target = tmp_path / "policy.onnx"
    p = subprocess.Popen([sys.executable, "-c", EXPORTER, str(target)])
    deadline = time.monotonic() + 120
    while not any(f.name.endswith(".data") and f.stat().st_size for f in tmp_path.rglob("*") if f.is_file()):
        assert p.poll() is None and time.monotonic() < deadline
        time.sleep(0.01)
    p.send_signal(signal.SIGKILL)
    p.wait()
    (left,) = tmp_path.iterdir()
    assert not target.exists() and left.is_dir() and is_temporary(left)
    assert sorted(f.name for f in left.iterdir()) == ["policy.onnx", "policy.onnx.data"]
    assert all(within_temporary(f, tmp_path) for f in left.iterdir())
    remove_temporaries(tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_the_next_export_removes_what_a_killed_one_left_and_nothing_else(tmp_path, monkeypatch):
    run, out = tmp_path / "run", tmp_path / "out"
    run.mkdir()
    out.mkdir()
    save_config(run, train_preset("ci"))
    torch.save({"actor_state_dict": {}, "iter": 0}, run / "model_0.pt")

    def runner(cfg, checkpoint):  # the exporter only (the weights are not under test)
        def export_policy_to_jit(folder, name):
            (Path(folder) / name).write_bytes(b"jit")

        return type("Runner", (), {"export_policy_to_jit": staticmethod(export_policy_to_jit)})

    monkeypatch.setattr(policy, "_runner", runner)
    ours = [
        ".policy_jit.pt.k3j4h5g6.tmp",
        ".policy_jit.pt.a1b2c3d4.tmp",
        ".policy_jit.decode.json.q9w8e7r6.tmp",
    ]
    (out / ours[0]).mkdir()
    (out / ours[0] / "policy_jit.pt").write_bytes(b"half")
    for name in ours[1:]:
        (out / name).write_bytes(b"half")
    (out / ".notes.txt.tmp").write_text("another program's")  # not a temporary of the exported files
    (out / ".other.z1x2c3v4.tmp").mkdir()
    written = policy.export_policy(run, onnx=None, jit=out / "policy_jit.pt")
    assert written == [out / "policy_jit.pt", out / "policy_jit.decode.json"]
    assert (out / "policy_jit.pt").read_bytes() == b"jit"
    names = {f.name for f in out.iterdir()}
    assert names == {"policy_jit.pt", "policy_jit.decode.json", ".notes.txt.tmp", ".other.z1x2c3v4.tmp"}


@pytest.mark.parametrize("kind", ["file", "folder"])
def test_a_writer_removes_temporary_files_and_folders_of_its_own_folder(tmp_path, kind):
    leftover = tmp_path / ".model_3.pt.ab12cd34.tmp"
    if kind == "folder":
        leftover.mkdir()
        (leftover / "model_3.pt").write_bytes(b"half")
    else:
        leftover.write_bytes(b"half")
    (tmp_path / "model_2.pt").write_bytes(b"whole")
    remove_temporaries(tmp_path)
    assert [f.name for f in tmp_path.iterdir()] == ["model_2.pt"]

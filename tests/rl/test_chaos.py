"""Chaos (issue 35 item 4): SIGKILLs at random instants and inside file writes, a resume after each,
and nothing lost: every file complete and valid or absent after each kill, the final outputs equal to
an uninterrupted run's (``scripts/chaos.py`` runs the same jobs and prints the figures for the docs).

The ``slow`` tests run the real CLI: ``train`` of the ``ci`` preset for 40 iterations under 12 kills,
``reproduce`` (train, eval, figures, video, report) and ``export`` (1 kHz trajectories, ONNX and
TorchScript) under 6 each. The fast tests check the checker itself (a file cut short of every kind it
knows is refused, so a pass means something) and the fixes the chaos runs called for: no half video
or PNG under its name, no empty lock, the temporaries of killed writes removed by the next writer.
"""

from __future__ import annotations

import gzip
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
import chaos  # noqa: E402
from chaos_checks import ChaosError, check_tree, compare_trees  # noqa: E402

from clothfling.atomic import atomic_output, is_temporary  # noqa: E402
from clothfling.config import ConfigError  # noqa: E402
from clothfling.runlock import LOCK_NAME, UNREADABLE_STALE_S, holding  # noqa: E402

SEED = 2026


def _complete_files(folder: Path) -> list[Path]:
    """One complete, valid file of each kind the chaos runs write."""
    import imageio.v2 as imageio
    import onnx
    from onnx import TensorProto, helper
    from PIL import Image
    from torch.utils.tensorboard import SummaryWriter

    folder.mkdir()
    (folder / "a.json").write_text(json.dumps({"x": [1.5] * 50}))
    (folder / "metrics.csv").write_text("iteration,loss\n" + "".join(f"{i},{i / 3}\n" for i in range(40)))
    torch.save({"w": torch.arange(4000.0)}, folder / "model_0.pt")
    np.savez(folder / "cloth_000.npz", q=np.ones((500, 14)))
    Image.fromarray(np.full((64, 64, 3), 90, np.uint8)).save(folder / "fig.png")
    with imageio.get_writer(folder / "rollout.mp4", fps=30, codec="libx264", macro_block_size=16) as w:
        for i in range(10):
            w.append_data(np.full((64, 64, 3), 20 * i, np.uint8))
    x = helper.make_tensor_value_info("obs", TensorProto.FLOAT, [1, 4])
    y = helper.make_tensor_value_info("actions", TensorProto.FLOAT, [1, 4])
    graph = helper.make_graph([helper.make_node("Relu", ["obs"], ["actions"])], "g", [x], [y])
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]), folder / "policy.onnx")
    (folder / "REPORT.md").write_text("# report\n" + "line\n" * 40)
    (folder / "rows.jsonl.gz").write_bytes(gzip.compress(b'{"a": 1}\n' * 200, mtime=0))
    (folder / LOCK_NAME).write_text(json.dumps({"pid": 1, "host": "h", "started": "t"}))
    writer = SummaryWriter(str(folder / "tb"))
    for i in range(30):
        writer.add_scalar("loss", float(i), i)
    writer.close()
    return sorted(p for p in folder.rglob("*") if p.is_file())


def test_the_checks_refuse_a_file_cut_short_of_every_kind(tmp_path):
    made = _complete_files(tmp_path / "run")
    assert check_tree(tmp_path / "run") == (len(made), 0)
    for path in made:
        data = path.read_bytes()
        cut = len(data) // 2
        while data[cut - 1 : cut] == b"\n":  # not at a line's end: a text file cut there looks whole
            cut -= 1
        path.write_bytes(data[:cut])
        if path.name.startswith("events.out.tfevents."):  # an append-only log: a cut tail is counted
            path.write_bytes(data[:-3])
            assert check_tree(tmp_path / "run") == (len(made), 1)
            flipped = bytearray(data)
            flipped[len(data) // 2] ^= 0xFF
            path.write_bytes(bytes(flipped))
        with pytest.raises(ChaosError, match=path.name):
            check_tree(tmp_path / "run")
        path.write_bytes(data)
    (tmp_path / "run" / "notes.xyz").write_text("?")
    with pytest.raises(ChaosError, match="no check for this kind"):
        check_tree(tmp_path / "run")


def test_compare_finds_a_changed_tensor_byte_or_array(tmp_path):
    ref, out = tmp_path / "ref", tmp_path / "out"
    _complete_files(ref)
    _complete_files(out)
    (ref / LOCK_NAME).unlink()
    with pytest.raises(ChaosError, match="left behind"):  # a lock left in the chaos run's folder
        compare_trees(ref, out)
    (out / LOCK_NAME).unlink()
    counts = compare_trees(ref, out)  # the tb events differ (wall times) and are not compared
    assert counts["bytes_differing"] == 0 and counts["tensors"] == 1 and counts["arrays"] == 1
    torch.save({"w": torch.arange(4000.0).index_fill(0, torch.tensor([7]), 7.5)}, out / "model_0.pt")
    with pytest.raises(ChaosError, match=r"model_0\.pt\.w: tensors differ"):
        compare_trees(ref, out)
    torch.save({"w": torch.arange(4000.0)}, out / "model_0.pt")
    (out / "REPORT.md").write_text("# report\n" + "line\n" * 39 + "lime\n")
    with pytest.raises(ChaosError, match="REPORT.md: 1 bytes differ"):
        compare_trees(ref, out)


def _script_saved(path: Path, hash_seed: int, weight: float = 0.0) -> None:
    """A TorchScript Linear saved by a fresh process with ``PYTHONHASHSEED=hash_seed``."""
    code = (
        "import sys, torch\n"
        "torch.manual_seed(0)\n"
        "m = torch.nn.Sequential(torch.nn.Linear(4, 3))\n"
        "m[0].weight.data[0, 0] += float(sys.argv[2])\n"
        "torch.jit.save(torch.jit.script(m), sys.argv[1])\n"
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONHASHSEED": str(hash_seed)}
    subprocess.run([sys.executable, "-c", code, str(path), str(weight)], env=env, check=True)


def test_compare_takes_torchscript_files_record_by_record(tmp_path):
    """The same module scripted by two processes: TorchScript writes a module's constant lines in the
    order of a Python set (hash seeds 0 and 2 give the two orders) and an id hashed from its records, so
    the bytes differ; the chaos export failed on it once (``policy_jit.pt: 6952 bytes differ``). Compared
    record by record they are equal, and a changed weight is still found."""
    ref, out = tmp_path / "ref" / "policy_jit.pt", tmp_path / "out" / "policy_jit.pt"
    _script_saved(ref, 0)
    _script_saved(out, 2)
    assert ref.read_bytes() != out.read_bytes()
    assert compare_trees(ref.parent, out.parent)["bytes_differing"] == 0
    _script_saved(out, 0, weight=0.5)
    with pytest.raises(ChaosError, match=r"policy_jit\.pt: record .*/data/0: \d bytes differ"):
        compare_trees(ref.parent, out.parent)


def _slow_writer(target: Path) -> subprocess.Popen:
    """A process that writes ``target`` through ``atomic_output`` for ever (a video encoder's pace)."""
    code = (
        "import sys, time; from pathlib import Path; from clothfling.atomic import atomic_output\n"
        "with atomic_output(Path(sys.argv[1])) as tmp:\n"
        "    f = open(tmp, 'wb')\n"
        "    while True:\n"
        "        f.write(b'frame' * 1000); f.flush(); time.sleep(0.01)\n"
    )
    return subprocess.Popen([sys.executable, "-c", code, str(target)])


def test_a_kill_mid_encode_leaves_no_video_under_its_name(tmp_path):
    target = tmp_path / "rollout.mp4"
    p = _slow_writer(target)
    deadline = time.monotonic() + 120
    while not any(is_temporary(f) and f.stat().st_size > 0 for f in tmp_path.iterdir()):
        assert p.poll() is None and time.monotonic() < deadline
        time.sleep(0.01)
    p.send_signal(signal.SIGKILL)
    p.wait()
    left = list(tmp_path.iterdir())
    assert not target.exists() and len(left) == 1 and is_temporary(left[0])
    assert left[0].suffix == ".mp4"  # the encoder picks its format by the suffix
    with holding(tmp_path):  # the next writer of the folder removes it
        assert [f.name for f in tmp_path.iterdir()] == [LOCK_NAME]
    with pytest.raises(RuntimeError), atomic_output(target) as tmp:  # a failing encoder: nothing left
        tmp.write_bytes(b"half")
        raise RuntimeError("encoder failed")
    assert list(tmp_path.iterdir()) == []


def test_a_lock_is_never_empty_and_an_old_unreadable_one_is_taken_over(tmp_path, capsys):
    with holding(tmp_path) as lock:
        held = json.loads(lock.read_text())
        assert held["pid"] == os.getpid()
        assert [f.name for f in tmp_path.iterdir()] == [LOCK_NAME]  # its temporary file is gone
    (tmp_path / LOCK_NAME).write_text("")  # what a kill between create and write left (older versions)
    with pytest.raises(ConfigError, match="another writer keeps creating it"), holding(tmp_path):
        pass
    old = time.time() - UNREADABLE_STALE_S - 1
    os.utime(tmp_path / LOCK_NAME, (old, old))
    with holding(tmp_path):
        pass
    assert "is unreadable and" in capsys.readouterr().err
    assert not (tmp_path / LOCK_NAME).exists()


def test_a_reused_eval_gets_its_page_back(tmp_path, monkeypatch):
    """A kill between eval.json and eval.md: the next reproduce reuses eval.json and rewrites the page."""
    from clothfling.config import EvalCfg
    from clothfling.eval import reproduce as rep
    from clothfling.eval.evaluate import summarise
    from clothfling.presets import train_preset
    from clothfling.rl.checkpoint import save_config
    from clothfling.task.rewards import TERMS

    run = tmp_path / "full-s0"
    run.mkdir()
    save_config(run, train_preset("ci"))
    sd = {"actor_state_dict": {"w": torch.tensor([1.0])}, "critic_state_dict": {}}
    torch.save(sd | {"optimizer_state_dict": {}, "iter": 1}, run / "model_1.pt")
    row = {"length": 0.5, "coverage_height_aware": 0.9, "coverage_projected": 0.9, "flipped": 0.0}
    row |= {"overlap": 1.0, "safety_violation": False, "diverged": False, "total": 3.0}
    row |= {f"{k}_raw": 0.0 for k in TERMS} | {f"{k}_weighted": 0.0 for k in TERMS}
    ev = EvalCfg(n_cloths=1, seed=1_000_003)
    result = summarise([row], method="full", checkpoint="full-s0/model_1.pt", seed=ev.seed, limits="off")
    result |= rep.provenance(rep.load_config(run), run / "model_1.pt")
    calls = []
    monkeypatch.setattr(rep, "evaluate", lambda d, e: calls.append(e) or result)
    rep.eval_or_reuse(run, ev)
    page = (run / "eval.md").read_bytes()
    for damage in ((run / "eval.md").unlink, lambda: (run / "eval.md").write_text("an older eval\n")):
        damage()
        rep.eval_or_reuse(run, ev)
        assert (run / "eval.md").read_bytes() == page and len(calls) == 1  # reused, page rewritten


def _run(job: chaos.Job, tmp_path: Path, kills: int) -> chaos.Report:
    report = chaos.chaos(job, tmp_path, kills, SEED)
    print("\n" + report.line())
    return report


@pytest.mark.slow
def test_chaos_train_40_iterations_under_12_kills(tmp_path):
    report = _run(chaos.train_job(), tmp_path, 12)
    inside = [k for k in report.kills if k.inside_write]
    assert len(report.kills) >= 10 and len(inside) >= 3
    assert any(Path(n).name.startswith(".model_") for k in inside for n in k.left)  # a checkpoint write
    assert report.compared["tensors"] > 0 and report.compared["bytes_differing"] == 0


@pytest.mark.slow
def test_chaos_reproduce_under_6_kills(tmp_path):
    report = _run(chaos.reproduce_job(), tmp_path, 6)
    assert len(report.kills) == 6 and sum(k.inside_write for k in report.kills) >= 2
    assert report.compared["bytes_differing"] == 0


@pytest.mark.slow
def test_chaos_export_under_6_kills(tmp_path):
    report = _run(chaos.export_job(), tmp_path, 6)
    assert len(report.kills) == 6 and sum(k.inside_write for k in report.kills) >= 2
    assert {k.step for k in report.kills} == {0, 1}  # the trajectories and the ONNX/TorchScript export
    assert report.compared["arrays"] > 0 and report.compared["bytes_differing"] == 0

"""Seeded smoke training (ci preset), resume, evaluation schema and determinism, checkpoint errors."""

import dataclasses
import json

import pytest
import torch

from clothfling.cli import main
from clothfling.config import ConfigError, EvalCfg
from clothfling.eval.evaluate import evaluate
from clothfling.presets import train_preset
from clothfling.rl.checkpoint import (
    CheckpointError,
    checkpoints,
    load_checkpoint,
    load_config,
    resolve_checkpoint,
)
from clothfling.rl.train import train

torch.set_num_threads(1)
EV = EvalCfg(n_cloths=3, batch_envs=3)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "ci"
    cfg = dataclasses.replace(train_preset("ci"), iterations=3)
    last = train(cfg, out, progress=False)
    return out, last


def test_smoke_training_writes_everything(run):
    out, last = run
    assert [it for it, _ in checkpoints(out)] == [0, 1, 2] and last.name == "model_2.pt"
    rows = (out / "metrics.csv").read_text().strip().splitlines()
    assert len(rows) == 4 and rows[0].startswith("iteration,episodes")
    assert (out / "config.json").is_file() and any((out / "tb").iterdir())
    data = load_checkpoint(last, "cpu")
    assert data["iter"] == 2
    assert all(torch.isfinite(v).all() for v in data["actor_state_dict"].values())


def test_existing_run_is_never_overwritten(run):
    out, _ = run
    with pytest.raises(ConfigError, match="--resume"):
        train(train_preset("ci"), out, progress=False)


def test_resume_continues_at_the_next_iteration(run, tmp_path):
    out, _ = run
    killed = tmp_path / "killed"
    killed.mkdir()
    for name in ("config.json", "metrics.csv", "model_0.pt"):
        (killed / name).write_bytes((out / name).read_bytes())  # as if killed after saving iteration 0
    last = train(load_config(killed), killed, resume=True, progress=False)
    its = [int(r.split(",")[0]) for r in (killed / "metrics.csv").read_text().splitlines()[1:]]
    assert its == [0, 1, 2] and last.name == "model_2.pt"


def _tensors(obj, prefix=""):
    if torch.is_tensor(obj):
        return {prefix: obj}
    if isinstance(obj, dict):
        return {k: v for key, val in obj.items() for k, v in _tensors(val, f"{prefix}.{key}").items()}
    if isinstance(obj, (list, tuple)):
        return {k: v for i, val in enumerate(obj) for k, v in _tensors(val, f"{prefix}[{i}]").items()}
    return {}


def test_training_is_bit_identical_for_the_same_seed(run, tmp_path):
    """Same seed, same CPU: every checkpoint tensor (weights, optimiser, normaliser, RNG states) and
    metrics.csv byte for byte (the determinism README states)."""
    out, _ = run
    again = tmp_path / "again"
    train(dataclasses.replace(train_preset("ci"), iterations=3), again, progress=False)
    for it, path in checkpoints(out):
        a = _tensors(torch.load(path, weights_only=True))
        b = _tensors(torch.load(again / path.name, weights_only=True))
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a), it
    assert (out / "metrics.csv").read_bytes() == (again / "metrics.csv").read_bytes()


def test_eval_schema_and_determinism(run):
    out, _ = run
    a = evaluate(out, EV)
    b = evaluate(out, EV)
    assert a["n_cloths"] == 3 and len(a["per_cloth"]) == 3
    for kind in ("height_aware", "projected"):
        assert set(a["coverage"][kind]) == {"mean", "std", "frac_above_80"}
        assert 0.0 <= a["coverage"][kind]["mean"] <= 1.01
    for term in ("area", "height", "corner_x", "direction", "total"):
        assert set(a["rewards"][term]) == {"raw", "weighted"}
        assert set(a["rewards"][term]["raw"]) == {"mean", "std"}
    assert {"length", "coverage_height_aware"} <= set(a["per_cloth"][0])
    assert json.dumps(a) == json.dumps(b)  # same checkpoint and seed -> identical numbers


def test_bad_checkpoints_give_clear_errors(run, tmp_path):
    out, _ = run
    with pytest.raises(CheckpointError, match="does not exist"):
        resolve_checkpoint(tmp_path / "nope")
    with pytest.raises(CheckpointError, match="no model_"):
        resolve_checkpoint(tmp_path)
    bad = tmp_path / "model_0.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a torch checkpoint"):
        load_checkpoint(bad, "cpu")
    torch.save({"weights": torch.zeros(2)}, bad)
    with pytest.raises(CheckpointError, match="not a clothfling"):
        load_checkpoint(bad, "cpu")
    assert main(["eval", str(tmp_path / "nope")]) == 2


def test_torchrun_ranks_get_their_own_gpu_and_cloths(monkeypatch):
    from clothfling.rl.train import _per_rank

    cfg = train_preset("ci")
    assert _per_rank(cfg) == (cfg, True)
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "1")
    monkeypatch.setenv("LOCAL_RANK", "1")
    ranked, main = _per_rank(cfg)
    assert not main and ranked.env.sim.device == "cuda:1" and ranked.env.seed == cfg.env.seed + 1


def test_reproduce_writes_report_and_resumes(tmp_path):
    from clothfling.eval.reproduce import reproduce

    cfg = dataclasses.replace(train_preset("ci"), iterations=1)
    out = tmp_path / "repro"
    report = reproduce(cfg, ("full", "single-length"), out, EV, video=False, progress=False)
    text = report.read_text()
    assert "Table I" in text and "Table II" in text and "single-length" in text
    for name in ("fig2_learning.png", "fig3_rollout.png", "fig4_envs.png", "coverage_vs_length.png"):
        assert (out / name).stat().st_size > 10_000
    before = (out / "full-s0" / "model_0.pt").stat().st_mtime_ns
    reproduce(cfg, ("full",), out, EV, video=False, progress=False)  # finished runs are reused
    assert (out / "full-s0" / "model_0.pt").stat().st_mtime_ns == before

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


def test_resume_continues_at_the_next_iteration_bit_for_bit(run, tmp_path):
    """Killed after saving iteration 0 while writing iteration 1's CSV row (cut short): the resume
    drops the partial row and ends identical to the uninterrupted run, every tensor and CSV byte."""
    out, _ = run
    killed = tmp_path / "killed"
    killed.mkdir()
    for name in ("config.json", "model_0.pt"):
        (killed / name).write_bytes((out / name).read_bytes())
    rows = (out / "metrics.csv").read_text().splitlines(keepends=True)
    (killed / "metrics.csv").write_text("".join(rows[:2]) + rows[2][: len(rows[2]) // 2])
    last = train(load_config(killed), killed, resume=True, progress=False)
    assert last.name == "model_2.pt"
    _assert_same_run(out, killed)


def test_an_extended_run_is_the_longer_run(run, tmp_path):
    """``train --resume DIR --iterations N``: a 2-iteration run extended to 3 ends identical to the
    3-iteration run (nothing in training depends on the total), and its config says 3."""
    out, _ = run
    short = tmp_path / "short"
    train(dataclasses.replace(train_preset("ci"), iterations=2), short, progress=False)
    train(dataclasses.replace(load_config(short), iterations=3), short, resume=True, progress=False)
    assert load_config(short).iterations == 3
    _assert_same_run(out, short)


def _tensors(obj, prefix=""):
    if torch.is_tensor(obj):
        return {prefix: obj}
    if isinstance(obj, dict):
        return {k: v for key, val in obj.items() for k, v in _tensors(val, f"{prefix}.{key}").items()}
    if isinstance(obj, (list, tuple)):
        return {k: v for i, val in enumerate(obj) for k, v in _tensors(val, f"{prefix}[{i}]").items()}
    return {}


def _assert_same_run(a, b) -> None:
    """Every checkpoint tensor (weights, optimiser, normaliser, RNG and env state) and metrics.csv equal."""
    assert [p.name for _, p in checkpoints(a)] == [p.name for _, p in checkpoints(b)]
    for it, path in checkpoints(a):
        ta = _tensors(torch.load(path, weights_only=True))
        tb = _tensors(torch.load(b / path.name, weights_only=True))
        assert ta.keys() == tb.keys() and all(torch.equal(ta[k], tb[k]) for k in ta), it
    assert (a / "metrics.csv").read_bytes() == (b / "metrics.csv").read_bytes()


def test_same_seed_is_bit_identical_also_when_killed_before_the_first_checkpoint(run, tmp_path):
    """Same seed, same CPU -> the same run (README's determinism). Started here as the resume of a run
    killed before its first checkpoint (config.json, a half-written temporary file): it starts over."""
    out, _ = run
    again = tmp_path / "again"
    again.mkdir()
    (again / "config.json").write_bytes((out / "config.json").read_bytes())
    (again / ".model_0.pt.x1y2.tmp").write_bytes(b"PK\x03\x04half")
    train(load_config(again), again, resume=True, progress=False)
    _assert_same_run(out, again)
    assert not list(again.glob(".*.tmp"))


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


def test_fixed_std_and_lr_schedules_set_every_iteration(tmp_path):
    """``ppo.final_std`` > 0: the std is not learned but falls linearly from init_std to final_std,
    and the saved actor holds the last iteration's value; ``schedule = linear``: the learning rate
    falls linearly from learning_rate towards 0."""
    cfg = train_preset("ci")
    ppo = dataclasses.replace(cfg.ppo, init_std=0.5, final_std=0.1, schedule="linear", learning_rate=3e-4)
    cfg = dataclasses.replace(cfg, iterations=3, ppo=ppo)
    last = train(cfg, tmp_path / "sched", progress=False)
    rows = (tmp_path / "sched" / "metrics.csv").read_text().strip().splitlines()
    col = rows[0].split(",").index("action_std")
    assert [float(r.split(",")[col]) for r in rows[1:]] == pytest.approx([0.5, 0.3, 0.1], abs=1e-6)
    col = rows[0].split(",").index("learning_rate")
    assert [float(r.split(",")[col]) for r in rows[1:]] == pytest.approx([3e-4, 2e-4, 1e-4], rel=1e-9)
    actor = load_checkpoint(last, "cpu")["actor_state_dict"]
    assert torch.allclose(actor["distribution.std_param"], torch.full((55,), 0.1))


def test_reach_curriculum_moves_the_box_front_each_iteration(tmp_path):
    """``curriculum_front``: the env's DMP box front edge rises linearly to the configured one over
    curriculum_iterations and then stays; the saved config keeps the full box (what eval uses)."""
    cfg = train_preset("ci")
    x0, x1 = cfg.env.dmp.x_range
    cfg = dataclasses.replace(cfg, iterations=4, curriculum_front=0.15, curriculum_iterations=2)
    seen = []
    train(cfg, tmp_path / "cur", progress=False, env_hook=seen.append)
    rows = (tmp_path / "cur" / "metrics.csv").read_text().strip().splitlines()
    col = rows[0].split(",").index("curriculum/dmp_front")
    mid = 0.15 + (x1 - 0.15) / 2
    assert [float(r.split(",")[col]) for r in rows[1:]] == pytest.approx([0.15, mid, x1, x1], abs=1e-9)
    assert seen[0].cfg.dmp.x_range == (x0, x1)
    assert load_config(tmp_path / "cur").env.dmp.x_range == (x0, x1)


def test_reach_curriculum_front_must_keep_the_zero_action_inside():
    cfg = train_preset("ci")
    with pytest.raises(ConfigError, match="train.curriculum_front"):
        dataclasses.replace(cfg, curriculum_front=-0.15, curriculum_iterations=2)
    with pytest.raises(ConfigError, match="train.curriculum_iterations"):
        dataclasses.replace(cfg, curriculum_front=0.2, curriculum_iterations=0)


def test_wandb_logger_writes_an_offline_run(tmp_path, monkeypatch):
    """--logger wandb: RSL-RL's W&B writer gets the scalars (offline here), TensorBoard and CSV still."""
    pytest.importorskip("wandb")
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_DIR", str(tmp_path))
    monkeypatch.setenv("WANDB_SILENT", "true")
    out = tmp_path / "run"
    train(dataclasses.replace(train_preset("ci"), iterations=1), out, progress=False, logger="wandb")
    runs = list((tmp_path / "wandb").glob("offline-run-*/run-*.wandb"))
    assert len(runs) == 1 and runs[0].stat().st_size > 0
    assert list((out / "tb").glob("events.*")) and (out / "metrics.csv").read_text().count("\n") == 2

"""Multi-seed tables and method comparisons, checked against numbers worked out by hand.

The evals are synthetic (``summarise`` over made-up per-cloth rows), so the statistics are tested
without any simulation; one end-to-end test runs ``reproduce`` and ``report`` on the ci preset.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil

import pytest
import torch

from clothfling.cli import main
from clothfling.config import ConfigError, EvalCfg
from clothfling.eval import reproduce as rep
from clothfling.eval.evaluate import summarise
from clothfling.eval.report import eval_markdown, table_i, table_ii
from clothfling.eval.seeds import comparisons, difference, pool, spread
from clothfling.eval.tables import comparison_table, ordering_lines, per_seed_table, verdict
from clothfling.presets import train_preset
from clothfling.rl.checkpoint import POLICY_NAME, save_config, save_policy
from clothfling.task.rewards import TERMS

LENGTHS = (0.5, 0.6)
EVAL_SEED = 1_000_003


def fake_eval(method: str, totals: list[float], cover: list[float], lengths=LENGTHS, seed=EVAL_SEED) -> dict:
    """An eval JSON whose cloths have total reward ``totals``, coverage ``cover`` and corner-x total/10."""
    rows = []
    for length, t, c in zip(lengths, totals, cover, strict=True):
        row = {"length": length, "coverage_height_aware": c, "coverage_projected": c, "flipped": 0.0}
        row |= {"overlap": 1.0, "safety_violation": False, "diverged": False, "total": t}
        row |= {f"{k}_raw": 0.0 for k in TERMS} | {f"{k}_weighted": 0.0 for k in TERMS}
        row["corner_x_raw"] = t / 10
        rows.append(row)
    return summarise(rows, method=method, checkpoint=f"runs/{method}/model_9.pt", seed=seed, limits="off")


# full: per-seed mean r_T 11 and 15; static-start: 10.5 and 13.5; single-length: 5 and 6.
FULL = {0: fake_eval("full", [10, 12], [0.9, 1.0]), 1: fake_eval("full", [14, 16], [0.75, 0.95])}
STATIC = {
    0: fake_eval("static-start", [9, 12], [0.8, 1.0]),
    1: fake_eval("static-start", [12, 15], [0.7, 0.8]),
}
SINGLE = {
    0: fake_eval("single-length", [5, 5], [0.5, 0.7]),
    1: fake_eval("single-length", [6, 6], [0.5, 0.7]),
}


def test_spread_is_mean_sample_std_and_standard_error():
    s = spread([1.0, 2.0, 3.0, 4.0])
    assert s["mean"] == 2.5 and s["n"] == 4
    assert s["std"] == pytest.approx(math.sqrt(5 / 3))  # sum of squares 5, n - 1 = 3
    assert s["se"] == pytest.approx(math.sqrt(5 / 3) / 2)
    assert spread([7.0]) == {"n": 1, "mean": 7.0, "std": None, "se": None}


def test_pool_gives_std_over_all_cloths_and_se_over_seeds():
    p = pool(FULL)
    total = p["rewards"]["total"]["raw"]
    assert total["mean"] == pytest.approx(13.0)
    assert total["std"] == pytest.approx(math.sqrt(5.0))  # population std of 10, 12, 14, 16
    over = p["over_seeds"]["total"]
    assert over["mean"] == pytest.approx(13.0) and over["std"] == pytest.approx(2 * math.sqrt(2))
    assert over["se"] == pytest.approx(2.0)  # sample std of (11, 15) / sqrt(2)
    assert p["over_seeds"]["above_80_height_aware"]["mean"] == pytest.approx(0.75)  # 2/2 and 1/2 above 80 %
    assert (p["n_cloths"], p["n_episodes"], p["train_seeds"]) == (2, 4, [0, 1])
    assert "per_cloth" not in p and set(p["per_seed"]) == {"0", "1"}
    assert pool({0: FULL[0]})["over_seeds"]["total"]["se"] is None


def test_difference_is_paired_by_seed_and_per_cloth_on_the_first_seed():
    d = difference(FULL, STATIC, "r_T")
    assert d["seeds"] == [0, 1]
    assert d["over_seeds"]["mean"] == pytest.approx(1.0)  # (11 - 10.5 + 15 - 13.5) / 2
    assert d["over_seeds"]["se"] == pytest.approx(0.5)  # sample std of (0.5, 1.5) / sqrt(2)
    assert d["per_cloth"]["seed"] == 0 and d["per_cloth"]["mean"] == pytest.approx(0.5)  # (1, 0)
    assert d["per_cloth"]["se"] == pytest.approx(0.5)
    cov = difference(FULL, STATIC, "coverage")["over_seeds"]["mean"]
    assert cov == pytest.approx(((0.95 - 0.9) + (0.85 - 0.75)) / 2)


def test_other_cloths_cannot_be_pooled_or_compared():
    moved = {0: fake_eval("static-start", [9, 12], [0.8, 1.0], lengths=(0.5, 0.61))}
    with pytest.raises(ConfigError, match="same cloths"):
        difference(FULL, moved, "r_T")
    with pytest.raises(ConfigError, match="same cloths"):
        pool({0: FULL[0], 1: fake_eval("full", [1, 2], [1, 1], seed=EVAL_SEED + 1)})
    with pytest.raises(ConfigError, match="no common training seed"):
        difference({0: FULL[0]}, {1: STATIC[1]}, "r_T")


def test_verdict_counts_standard_errors_and_the_paper_sign():
    d = difference(FULL, SINGLE, "r_T")  # per-seed gaps 6 and 9: 7.5 ± 1.5
    assert verdict(d, +7.14) == "agrees (5.0 s.e.)"
    assert verdict(d, -1.0) == "disagrees (5.0 s.e.)"
    assert verdict(difference(FULL, STATIC, "r_T"), 2.01) == "agrees in sign, not resolved (2.0 s.e. < 2)"
    one = difference({0: FULL[0]}, {0: STATIC[0]}, "r_T")  # one seed: judged on the per-cloth s.e.
    assert verdict(one, 2.01) == "agrees in sign, not resolved (1.0 s.e. < 2)"


def test_tables_show_se_over_seeds_and_the_comparison():
    results = {"full": pool(FULL), "static-start": pool(STATIC)}
    t1 = table_i(results)
    assert "| full |" in t1 and "13.000 ± 2.236 [2.000]" in t1 and "corner_x 8.2±0.59" in t1
    t2 = table_ii(results)
    assert "90.00 ± 9.35 [5.00] | 75.00 [25.00]" in t2  # 0.9, 1.0, 0.75, 0.95; per seed 0.95, 0.85
    single = table_i({"full": pool({0: FULL[0]})})
    assert "11.000 ± 1.000 [n/a]" in single
    assert "[" not in table_i({"full": FULL[0]})  # one eval JSON: no s.e. over seeds
    assert "| full | 1 | 15.000 | 85.00 | 50.00 |" in per_seed_table(results)
    versus = comparisons({"full": FULL, "static-start": STATIC, "single-length": SINGLE})
    assert list(versus) == ["static-start", "single-length"]
    table = comparison_table(versus)
    assert "| static-start | r_T | +1.00 ± 0.50, n = 2 | +0.50 ± 0.50, s = 0 | +2.01 |" in table
    assert "| static-start | coverage | +7.50 ± 2.50 pp, n = 2 |" in table
    lines = ordering_lines(versus)
    assert "full − static-start = +1.000 ± 0.500 (s.e. over 2 seeds)" in lines[0]
    assert "24.63 vs 22.62" in lines[0] and lines[0].endswith("not resolved (2.0 s.e. < 2).")
    assert "agrees (5.0 s.e.)" in lines[1]
    assert comparisons({"static-start": STATIC}) == {}


def test_single_eval_markdown_is_unchanged_in_form():
    text = eval_markdown(FULL[0])
    assert "Table I" in text and "11.000 ± 1.000 |" in text


def _run_folder(path, method: str, seed: int):
    cfg = rep.cfg_for(rep.with_seed(train_preset("ci"), seed), method)
    path.mkdir(parents=True)
    save_config(path, cfg)
    _checkpoint(path / "model_1.pt", 1.0)
    return path


def _checkpoint(path, weight: float) -> None:
    """A minimal structurally valid training checkpoint whose actor is one weight."""
    sd = {"actor_state_dict": {"w": torch.tensor([weight])}, "critic_state_dict": {}}
    torch.save(sd | {"optimizer_state_dict": {}, "iter": 1}, path)


def test_group_runs_by_config_method_and_seed(tmp_path):
    runs = [
        _run_folder(tmp_path / "a", "single-length", 0),
        _run_folder(tmp_path / "policies" / "full-s1", "full", 1),
        _run_folder(tmp_path / "policies" / "full", "full", 0),
    ]
    grouped = rep.group_runs(runs)
    assert list(grouped) == ["full", "single-length"]
    assert grouped["full"] == {0: runs[2], 1: runs[1]}
    with pytest.raises(ConfigError, match="both full seed 0"):
        rep.group_runs([*runs, _run_folder(tmp_path / "b", "full", 0)])


def test_eval_json_is_reused_only_for_the_same_actor_weights_env_and_cloths(tmp_path, monkeypatch):
    run = _run_folder(tmp_path / "full", "full", 0)
    calls = []
    monkeypatch.setattr(rep, "evaluate", lambda d, ev: calls.append(ev) or FULL[0])
    ev = EvalCfg(n_cloths=2, seed=EVAL_SEED)
    made = rep.provenance(rep.load_config(run), run / "model_1.pt")
    stored = FULL[0] | {"checkpoint": "elsewhere/model_1.pt"} | made
    (run / "eval.json").write_text(json.dumps(stored))
    assert rep.eval_or_reuse(run, ev)["checkpoint"] == "elsewhere/model_1.pt" and not calls
    for stale in (EvalCfg(n_cloths=3, seed=EVAL_SEED), EvalCfg(n_cloths=2, seed=EVAL_SEED + 1)):
        rep.eval_or_reuse(run, stale)
    (run / "eval.json").write_text(json.dumps(stored))
    _checkpoint(run / "model_1.pt", 2.0)  # retrained under the same name
    rep.eval_or_reuse(run, ev)
    _checkpoint(run / "model_1.pt", 1.0)
    (run / "eval.json").write_text(json.dumps(stored))
    cfg = rep.load_config(run)
    save_config(run, dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, limits="velocity")))
    rep.eval_or_reuse(run, ev)  # another env config
    save_config(run, cfg)
    (run / "eval.json").write_text(json.dumps({k: v for k, v in stored.items() if k != "env_sha256"}))
    rep.eval_or_reuse(run, ev)  # an eval that does not say what it was made from
    (run / "eval.json").write_text("{not json")
    rep.eval_or_reuse(run, ev)
    assert len(calls) == 6
    (run / "eval.json").write_text(json.dumps(stored))
    assert rep.eval_or_reuse(run, ev) == stored and len(calls) == 6
    save_policy(run / "model_1.pt", run / POLICY_NAME)  # shipped as the actor-only file: same weights
    (run / "model_1.pt").unlink()
    assert rep.eval_or_reuse(run, ev) == stored and len(calls) == 6


def test_reproduce_two_seeds_then_report_from_shipped_folders(tmp_path):
    out = tmp_path / "rep"
    argv = ["--cloths", "2", "--no-video", "--out"]
    seeds = ["--seeds", "0", "1", "--no-progress"]
    assert (
        main(["reproduce", "--preset", "ci", "--methods", "full", "static-start", *seeds, *argv, str(out)])
        == 0
    )
    results = json.loads((out / "results.json").read_text())
    assert sorted(results) == ["full", "static-start"] and results["full"]["train_seeds"] == [0, 1]
    assert results["full"]["versus"]["static-start"]["r_T"]["over_seeds"]["n"] == 2
    text = (out / "REPORT.md").read_text()
    assert "full vs static-start" in text and "training seeds 0, 1" in text
    # Shipped form: config.json + final checkpoint + metrics.csv, named policies/<method>[-s<seed>].
    shipped = []
    for name, src in (("full", "full-s0"), ("full-s1", "full-s1"), ("static-start", "static-start-s0")):
        dst = tmp_path / "policies" / name
        dst.mkdir(parents=True)
        for f in ("config.json", "model_1.pt", "metrics.csv", "eval.json", "eval.cloths.jsonl.gz"):
            shutil.copy(out / src / f, dst / f)
        shipped.append(dst)
    before = (shipped[0] / "eval.json").stat().st_mtime_ns
    assert main(["report", *map(str, shipped), *argv, str(tmp_path / "table")]) == 0
    assert (shipped[0] / "eval.json").stat().st_mtime_ns == before  # reused, not re-evaluated
    table = json.loads((tmp_path / "table" / "results.json").read_text())
    assert table["full"]["train_seeds"] == [0, 1] and table["static-start"]["train_seeds"] == [0]
    assert table["full"]["rewards"] == results["full"]["rewards"]
    assert main(["eval", str(shipped[0]), "--cloths", "2", "--json", str(tmp_path / "e.json")]) == 0


def test_a_field_added_at_its_default_keeps_the_stored_evals_matched():
    """``env_sha256`` of a committed run is the one its eval.json recorded before ``probe.pause_s``
    existed; a pause hashes differently, so an eval of the paper's probe is not reused for it."""
    from pathlib import Path

    from clothfling.eval.evaluate import env_sha256
    from clothfling.rl.checkpoint import load_config

    run = Path(__file__).parents[2] / "policies" / "full"
    cfg = load_config(run)
    assert env_sha256(cfg) == json.loads((run / "eval.json").read_text())["env_sha256"]
    probe = dataclasses.replace(cfg.env.probe, pause_s=1.0)
    assert env_sha256(dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, probe=probe))) != env_sha256(
        cfg
    )

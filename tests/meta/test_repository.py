"""The repository stays light (issue 33 item 2): what a fresh clone's working tree holds, checked
against git's own file list, so a stray checkpoint or search state fails here before it lands."""

import subprocess
from pathlib import Path

import pytest
import torch

from clothfling.eval.results import read_results
from clothfling.rl.checkpoint import (
    POLICY_NAME,
    actor_sha256,
    load_checkpoint,
    load_config,
)

ROOT = Path(__file__).resolve().parents[2]
TREE_LIMIT = 40 * 2**20  # bytes: a fresh clone's working tree
POLICY_LIMIT = 500 * 2**10  # bytes: one shipped policy file


def _tracked() -> list[Path]:
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return [ROOT / name for name in out.decode().split("\0") if name]


def test_a_clone_working_tree_is_under_40_mb():
    size = sum(p.stat().st_size for p in _tracked() if p.is_file())
    assert size < TREE_LIMIT, f"tracked files weigh {size / 2**20:.1f} MB"


def test_model_checkpoints_are_tracked_only_where_a_documented_resume_needs_them():
    readme = (ROOT / "policies" / "README.md").read_text()
    models = [p for p in _tracked() if p.name.startswith("model_") and p.suffix == ".pt"]
    folders = [p.parent.relative_to(ROOT) for p in models]
    assert len(set(folders)) == len(folders), "one checkpoint per resumable run"
    for folder in folders:
        assert f"clothfling train --resume {folder.as_posix()}`" in readme, folder
    assert not [p for p in _tracked() if p.name.endswith("_state.pt")], "search states belong in runs/"


def test_shipped_policy_files_are_small_and_hold_the_evaluated_weights():
    policies = [p for p in _tracked() if p.name == POLICY_NAME]
    assert len(policies) >= 2
    for path in policies:
        assert path.stat().st_size < POLICY_LIMIT, path
        data = load_checkpoint(path, "cpu", expect=load_config(path.parent), actor_only=True)  # same config
        assert set(data) == {"format", "actor_state_dict", "iter", "clothfling"}
        assert data["clothfling"]["config"], f"{path} lost the config it was trained with"
        recorded = read_results(path.parent / "eval.json").get("actor_sha256")
        assert recorded == actor_sha256(data), f"{path}: not the weights its eval.json was made from"


def test_every_run_folder_without_weights_is_listed_with_the_command_that_remakes_it():
    readme = (ROOT / "policies" / "README.md").read_text()
    assert "clothfling train --config policies/<folder>/config.json" in readme
    tracked = set(_tracked())
    for cfg in (p for p in tracked if p.name == "config.json" and p.parent.parent.name != "docs"):
        folder = cfg.parent
        if folder.parent == ROOT or not folder.is_relative_to(ROOT / "policies"):
            continue
        if any(p.parent == folder and p.suffix == ".pt" for p in tracked):
            continue
        top = folder.relative_to(ROOT / "policies").parts[0]
        assert f"`{top}" in readme, f"{folder} ships no weights and is not in policies/README.md"


def test_policy_record_drops_everything_but_the_actor(tmp_path):
    from clothfling.rl.checkpoint import policy_record

    data = {
        "actor_state_dict": {"w": torch.ones(3)},
        "critic_state_dict": {"v": torch.ones(2)},
        "optimizer_state_dict": {"state": {}},
        "iter": 7,
        "clothfling": {"config": "{}", "rng": {"torch": torch.zeros(4)}},
    }
    rec = policy_record(data)
    assert set(rec) == {"format", "actor_state_dict", "iter", "clothfling"} and rec["iter"] == 7
    assert rec["clothfling"] == {"config": "{}"} and rec["actor_state_dict"] is data["actor_state_dict"]

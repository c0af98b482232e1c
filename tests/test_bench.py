"""``clothfling bench --quick``: JSON schema and finite values (never timings)."""

import json
import math

import pytest

from clothfling.cli import main
from clothfling.config import ConfigError

KEYS = (
    "device",
    "envs",
    "s_per_sim_s_per_env",
    "env_frames_per_s",
    "max_stretch_pinned",
    "final_mean_height",
)


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


def test_quick_bench_writes_schema(tmp_path):
    path = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--skip-vbd", "--json", str(path)]) == 0
    data = json.loads(path.read_text())
    xpbd = data["cloth"]["backends"]["xpbd"]
    assert xpbd["device"] == "cpu" and xpbd["envs"] == 2
    for key in KEYS[2:] + ("compile_s", "flat_fraction"):
        assert _finite(xpbd[key]), key
    assert 1.0 <= xpbd["max_stretch_pinned"] < 1.5
    assert 0.0 <= xpbd["flat_fraction"] <= 1.0
    assert data["cloth"]["xpbd_big"]["envs"] == 4
    fid = data["fidelity"]["backends"]["xpbd"]
    for motion in fid["motions"].values():
        for key in ("coverage", "coverage_projected", "flipped_fraction", "overlap_ratio"):
            assert all(_finite(v) for v in motion[key]), key
    assert 0.0 <= fid["difficulty"]["mean_coverage"] <= 1.05
    assert not list(tmp_path.glob("*.tmp"))  # the atomic write leaves no temporary file


def test_bench_rejects_unknown_section():
    from clothfling.bench import BenchOpts

    with pytest.raises(ConfigError, match="bench.sections"):
        BenchOpts(sections=("nope",))
    with pytest.raises(ConfigError, match="bench.envs"):
        BenchOpts(envs=0)

"""``clothfling bench --sections peers`` at smoke size: schema, physics sanity, and the skipped rows.

CI installs no peer engine (they are the optional ``peers`` extra), so there its MuJoCo and Genesis rows
are skipped; the test accepts that and checks the reason names the package and the extra. The rows
that run must have a bounded peak stretch and end near the ground.
"""

from __future__ import annotations

import importlib.util
import json
import math

import pytest

from clothfling.bench import BenchOpts
from clothfling.bench.peers import ROWS, peers_section, run_row
from clothfling.bench.peers.scene import smoke_scene
from clothfling.config import ConfigError

FAST_ROWS = ("numba", "mujoco")
"""Rows cheap enough for every CI run (MuJoCo only where installed); the rest run in the slow test."""
SPEED_KEYS = {"1", "2"}


def _installed(package: str | None) -> bool:
    return package is None or importlib.util.find_spec(package) is not None


def check_row(row: str, r: dict) -> None:
    """Schema and physics sanity of one row of the section."""
    package = ROWS[row][2]
    if not _installed(package):
        assert set(r) == {"skipped"}
        assert "not installed" in r["skipped"] and "[peers]" in r["skipped"]
        return
    assert "skipped" not in r, f"{row} is installed but was skipped: {r.get('skipped')}"
    assert set(r["s_per_sim_s_per_env"]) == SPEED_KEYS
    assert all(v > 0 and math.isfinite(v) for v in r["s_per_sim_s_per_env"].values())
    for key in ("max_stretch", "landed_flat", "coverage", "settings"):
        assert key in r
    assert isinstance(r["landed_flat"], bool) and isinstance(r["settings"], dict) and r["settings"]
    assert 1.0 <= r["max_stretch"] < 1.5, f"{row}: peak stretch {r['max_stretch']}"
    assert 0.0 <= r["coverage"] <= 1.1
    assert r["final_mean_height"] < 0.1, f"{row}: ends {r['final_mean_height']:.3f} m above its rest height"


def run_section(rows: tuple[str, ...]) -> dict:
    out = peers_section(BenchOpts(quick=True, sections=("peers",), peers=rows))
    json.dumps(out)  # the JSON the CLI writes
    assert set(out["peers"]) == set(rows)
    assert out["env_counts"] == [1, 2]
    return out


def test_peers_section_smoke():
    out = run_section(FAST_ROWS)
    for row, r in out["peers"].items():
        check_row(row, r)
    assert out["skipped"] == {row: r["skipped"] for row, r in out["peers"].items() if "skipped" in r}
    numba = out["peers"]["numba"]
    assert numba["landed_flat"] and numba["coverage"] > 0.9  # our own cloth lands flat in the smoke scene


def test_missing_engine_is_skipped_with_its_reason(monkeypatch):
    real = importlib.util.find_spec
    gone = ("mujoco", "genesis")
    monkeypatch.setattr(importlib.util, "find_spec", lambda n, *a: None if n in gone else real(n, *a))
    assert run_row("mujoco", smoke_scene(), (1,)) == {
        "skipped": "mujoco is not installed (optional: pip install -e '.[peers]')"
    }
    assert "genesis-world is not installed" in run_row("genesis", smoke_scene(), (1,))["skipped"]


def test_unknown_row_is_refused():
    with pytest.raises(ConfigError, match="bench.peers"):
        BenchOpts(peers=("bullet",))


@pytest.mark.slow
def test_every_peer_row_smoke():
    out = run_section(tuple(ROWS))
    for row, r in out["peers"].items():
        check_row(row, r)
    assert set(out["numba_speedup"]) == {row for row, r in out["peers"].items() if "skipped" not in r}

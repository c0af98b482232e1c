"""``clothfling bench --sections peers``: the swing scene in the engines users would pick instead.

One row per engine, each built through its own public API at the settings its docs recommend for
cloth (docs/benchmarks.md, "Peers"), beside our numba and Warp paths and Newton VBD. Every row runs
the same ``scene.PeerScene`` through the same timed loop (``scene.drive``) at each of ``PEER_ENVS``
env counts. Engines are optional (``pip install -e '.[peers]'``) and imported only inside their row:
a row whose package is missing holds ``{"skipped": why}``.
"""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Callable

from clothfling.bench.peers.scene import PeerScene, drive, smoke_scene

PEER_ENVS = (1, 8)
"""Env counts of each row (``--quick``: ``QUICK_ENVS``)."""
QUICK_ENVS = (1, 2)

ROWS: dict[str, tuple[str, str, str | None]] = {
    "numba": ("ours", "numba", None),
    "warp": ("ours", "warp", None),
    "vbd": ("ours", "vbd", None),
    "mujoco": ("mujoco_flex", "flex", "mujoco"),
    "genesis": ("genesis_pbd", "pbd", "genesis"),
    "newton-style3d": ("newton_cloth", "style3d", None),
    "newton-xpbd": ("newton_cloth", "xpbd", None),
}
"""Row name -> (module of ``bench.peers``, its variant, the optional package it needs or None)."""


def missing_reason(package: str | None) -> str | None:
    """Why a row cannot run here (its package is not installed), or None."""
    if package is None or importlib.util.find_spec(package) is not None:
        return None
    dist = {"genesis": "genesis-world"}.get(package, package)
    return f"{dist} is not installed (optional: pip install -e '.[peers]')"


def row_maker(row: str) -> Callable:
    """The ``drive`` builder of ``row``, importing its engine only now."""
    module, variant, _ = ROWS[row]
    return importlib.import_module(f"clothfling.bench.peers.{module}").maker(variant)


def run_row(row: str, scene: PeerScene, env_counts: tuple[int, ...]) -> dict:
    """One row at each env count: the speed per count, physics and settings from the first count."""
    why = missing_reason(ROWS[row][2])
    if why:
        return {"skipped": why}
    make = row_maker(row)
    try:
        runs = {str(e): drive(make, scene, e) for e in env_counts}
    except Exception as err:  # a peer that fails here is reported, not fatal (ours are: a bug)
        if ROWS[row][0] == "ours":
            raise
        return {"skipped": f"failed to run here: {type(err).__name__}: {err}"}
    first = runs[str(env_counts[0])]
    keys = (
        "max_stretch",
        "landed_flat",
        "coverage",
        "coverage_projected",
        "overlap_ratio",
        "flat_fraction",
        "final_mean_height",
    )
    return {
        "s_per_sim_s_per_env": {e: r["s_per_sim_s_per_env"] for e, r in runs.items()},
        **{k: first[k] for k in keys},
        "settings": first["settings"],
        "runs": {e: {k: v for k, v in r.items() if k != "settings"} for e, r in runs.items()},
    }


def peers_section(opts) -> dict:
    """Every row of ``ROWS`` (``opts.peers``, if set) on the scene; ratios of numba to each row."""
    scene = smoke_scene() if opts.quick else PeerScene(swing_s=opts.swing_s, settle_s=opts.settle_s)
    env_counts = QUICK_ENVS if opts.quick else PEER_ENVS
    rows = opts.peers or tuple(ROWS)
    peers = {row: run_row(row, scene, env_counts) for row in rows}
    out: dict = {"scene": scene.describe(), "env_counts": list(env_counts), "peers": peers}
    base = peers.get("numba", {}).get("s_per_sim_s_per_env")
    if base:
        out["numba_speedup"] = {
            row: {e: r["s_per_sim_s_per_env"][e] / base[e] for e in base}
            for row, r in peers.items()
            if "skipped" not in r
        }
    out["skipped"] = {row: r["skipped"] for row, r in peers.items() if "skipped" in r}
    return out


def peers_summary(res: dict) -> list[str]:
    """One line per row."""
    lines = []
    for row, r in res["peers"].items():
        if "skipped" in r:
            lines.append(f"peers {row:15s} skipped: {r['skipped']}")
            continue
        speed = "  ".join(f"{e} env {v:.4f}" for e, v in r["s_per_sim_s_per_env"].items())
        lines.append(
            f"peers {row:15s} s/sim-s/env: {speed}  stretch {r['max_stretch']:.3f}  "
            f"coverage {r['coverage']:.3f}  flat {r['landed_flat']}"
        )
    return lines


__all__ = ["PEER_ENVS", "ROWS", "peers_section", "peers_summary"]

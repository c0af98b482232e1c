"""``clothfling bench`` sections ``fidelity`` (issue 6's motion suite on both backends) and
``convergence`` (the suite on xpbd under solver refinement).

Every motion runs on every suite length under each execution-time factor of ``TIME_SCALES``. A fling
bifurcates: a 2 % timing change decides whether the free edge folds over on landing, which moves a
single run's coverage by 30-50 points on either backend. So the backends are compared on ensemble
means per motion and length (``ensemble``), next to the nominal single runs (factor 1.0), which keep
the same keys as before (``coverage``, ``coverage_projected``, ``flipped_fraction``,
``overlap_ratio``). ``refinement`` holds the same gaps between xpbd and xpbd at ``REFINED``.
"""

from __future__ import annotations

import json
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor

import torch

from clothfling.bench.scenes import (
    HANG_Z,
    SUITE_LENGTHS,
    grasp_from_mid,
    motion_suite,
    run_suite,
)
from clothfling.config import ClothCfg, ConfigError, SimCfg
from clothfling.sim import collapse_padding, grid_triangles, make_cloth

REFINED = {"iterations": 8}
"""xpbd at 2x the default iterations (16 x 8, the ``convergence`` reference), a refinement check
beside the cross-check; finer substeps are marginal in float32 (``CONVERGENCE_RUNS``)."""


def suite_metrics(cloth, lengths: torch.Tensor, width: float) -> dict[str, torch.Tensor]:
    """(E,) coverage (both kinds), flipped fraction and overlap ratio of the final cloth state."""
    from clothfling.task.coverage import coverage, overlap_ratio
    from clothfling.task.mesh import flipped_fraction

    verts = collapse_padding(cloth.positions(), cloth.rows, cloth.cols)  # (E, n_max, 3) [m]
    tris = grid_triangles(cloth.n_max // cloth.cols, cloth.cols, verts.device)  # (F, 3)
    area = (lengths * width).to(verts.device)  # (E,) [m^2]
    return {
        "coverage": coverage(verts, tris, area, height_aware=True),
        "coverage_projected": coverage(verts, tris, area, height_aware=False),
        "flipped_fraction": flipped_fraction(verts, tris),
        "overlap_ratio": overlap_ratio(verts, tris),
    }


def per_motion(metrics: dict[str, torch.Tensor], names: list[str], scales: tuple[float, ...]) -> dict:
    """Split (M*K*L,) metrics (env order motion, scale, length) into nominal runs and ensemble stats."""
    m, k = len(names), len(scales)
    nominal = scales.index(1.0)
    out = {}
    for i, name in enumerate(names):
        entry: dict = {}
        ens: dict = {}
        for key, v in metrics.items():
            block = v.reshape(m, k, -1)[i].double().cpu()  # (K, L)
            entry[key] = block[nominal].tolist()
            ens[f"{key}_mean"] = block.mean(0).tolist()
            ens[f"{key}_std"] = block.std(0, correction=0).tolist()
        entry["ensemble"] = ens
        out[name] = entry
    return out


def difficulty(motions: dict[str, dict]) -> dict:
    """Best single fixed motion (ensemble-mean height-aware coverage over the lengths) vs length-aware.

    ``length_aware_mean`` lets each length pick its own best motion; the paper's ablations need it
    clearly above ``mean_coverage``.
    """
    cov = {name: torch.tensor(m["ensemble"]["coverage_mean"]) for name, m in motions.items()}  # (L,)
    best = max(cov, key=lambda n: float(cov[n].mean()))
    per_length_best = torch.stack(list(cov.values())).amax(0)  # (L,)
    return {
        "best_motion": best,
        "mean_coverage": float(cov[best].mean()),
        "spread": float(cov[best].max() - cov[best].min()),
        "length_aware_mean": float(per_length_best.mean()),
    }


def _gap_se(x: dict, v: dict, members: int) -> float | None:
    """Standard error [points] of one motion's mean xpbd - vbd ensemble gap over its lengths.

    Each length's ensemble mean has s.e. std / sqrt(K - 1) (std stored with correction 0), the
    lengths and backends are independent; None for a single member.
    """
    if members < 2:
        return None
    sx, sv = (torch.tensor(m["ensemble"]["coverage_std"], dtype=torch.float64) for m in (x, v))  # (L,)
    var = (sx.square() + sv.square()) / (members - 1)
    return 100.0 * float(var.sum().sqrt()) / len(sx)


def gaps(x: dict[str, dict], v: dict[str, dict], members: int) -> dict:
    """xpbd - vbd coverage gaps in points: nominal runs, ensemble means, per motion (signed, +- s.e.)."""

    def diff(key: str, ensemble: bool) -> dict[str, torch.Tensor]:
        get = (lambda m: m["ensemble"][f"{key}_mean"]) if ensemble else (lambda m: m[key])
        return {n: 100.0 * (torch.tensor(get(x[n])) - torch.tensor(get(v[n]))) for n in x}  # (L,)

    nominal, ens = diff("coverage", False), diff("coverage", True)
    ens_proj = diff("coverage_projected", True)
    return {
        "max_coverage_gap_points": max(float(d.abs().max()) for d in nominal.values()),
        "max_ensemble_gap_points": max(float(d.abs().max()) for d in ens.values()),
        "max_ensemble_gap_projected_points": max(float(d.abs().max()) for d in ens_proj.values()),
        "motion_mean_gap_points": {n: float(d.mean()) for n, d in ens.items()},
        "motion_mean_gap_se_points": {n: _gap_se(x[n], v[n], members) for n in x},
    }


def _suite_chunk(cloth_cfg: ClothCfg, sim: SimCfg, names: list[str], scales, lengths_1, settle: float):
    """The suite's motions ``names`` on one backend: (per-motion metrics, wall s, diverged envs)."""
    motions = [m for m in motion_suite() if m.name in names]
    runs = [mo.scaled(s) for mo in motions for s in scales]  # env block per (motion, scale)
    lengths = torch.tensor(lengths_1 * len(runs))  # (E,) env (m * K + k) * L + l
    mid0 = torch.tensor([0.0, 0.0, HANG_Z]).expand(len(lengths), 3)
    cloth = make_cloth(cloth_cfg, sim, lengths, grasp_from_mid(mid0, cloth_cfg.width).to(sim.device))
    t = time.perf_counter()
    run_suite(cloth, runs, cloth_cfg.width, settle, sim.frame_dt)
    wall = time.perf_counter() - t
    metrics = suite_metrics(cloth, lengths, cloth_cfg.width)
    return per_motion(metrics, [m.name for m in motions], scales), wall, int(cloth.diverged().sum())


def run_backend(cloth_cfg: ClothCfg, sim: SimCfg, names: list[str], scales, lengths_1, settle, workers: int):
    """The suite on one backend, its motions split over ``workers`` processes (Warp CPU is 1-thread)."""
    chunks = [names[i::workers] for i in range(min(workers, len(names)))]
    t = time.perf_counter()
    if len(chunks) == 1:
        results = [_suite_chunk(cloth_cfg, sim, chunks[0], scales, lengths_1, settle)]
    else:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(len(chunks), mp_context=ctx) as pool:
            futures = [
                pool.submit(_suite_chunk, cloth_cfg, sim, c, scales, lengths_1, settle) for c in chunks
            ]
            results = [f.result() for f in futures]
    merged = {k: v for r in results for k, v in r[0].items()}
    motions_out = {n: merged[n] for n in names}
    return {
        "wall_s": time.perf_counter() - t,
        "sim_wall_s": sum(r[1] for r in results),
        "workers": len(chunks),
        "diverged_envs": sum(r[2] for r in results),
        "motions": motions_out,
        "difficulty": difficulty(motions_out),
    }


REFERENCE_KEYS = (
    "lengths",
    "time_scales",
    "settle_s",
    "vbd_material",
    "vbd_iterations",
    "vbd_substeps",
    "vbd_contact_ke",
)
"""Suite settings that a reused VBD result must share with the run it is compared against."""
REFERENCE_DEFAULTS = {"vbd_substeps": 8, "vbd_contact_ke": 1.0e3}
"""Values of keys that files written before the key existed did not record (they all ran at these)."""


def reference_backend(paths: tuple[str, ...], plan: dict, names: list[str]) -> dict:
    """VBD motions ``names`` taken from earlier fidelity JSON files whose settings match ``plan``."""
    motions: dict = {}
    for path in paths:
        with open(path) as f:
            fid = json.load(f)
        fid = fid.get("fidelity", fid)
        for key in REFERENCE_KEYS:
            value = fid.get(key, REFERENCE_DEFAULTS.get(key))
            if value != plan[key]:
                raise ConfigError(
                    f"bench.vbd_reference: {path} has {key} = {value!r}; this run needs {plan[key]!r}"
                )
        motions |= fid["backends"]["vbd"]["motions"]
    missing = [n for n in names if n not in motions]
    if missing:
        raise ConfigError(f"bench.vbd_reference: no VBD result for motions {missing} in {list(paths)}")
    picked = {n: motions[n] for n in names}
    return {"reference_files": list(paths), "motions": picked, "difficulty": difficulty(picked)}


def _suite_plan(opts, quick_motions: int) -> tuple[list[str], tuple[float, ...], float]:
    """Motion names (``opts.motions`` or all), lengths [m] and settle time [s]; tiny when quick."""
    names = [m.name for m in motion_suite() if not opts.motions or m.name in opts.motions]
    if opts.quick:
        return names[:quick_motions], SUITE_LENGTHS[1:2], 0.1
    return names, SUITE_LENGTHS, 0.5


def fidelity_section(opts) -> dict:
    """Issue 6's motion suite on each backend (``opts``: a ``bench.BenchOpts``)."""
    cloth_cfg = ClothCfg()
    names, lengths_1, settle = _suite_plan(opts, quick_motions=2)
    out: dict = {
        "lengths": list(lengths_1),
        "time_scales": list(opts.time_scales),
        "settle_s": settle,
        "vbd_material": opts.vbd_material,
        "vbd_iterations": opts.vbd_iterations,
        "vbd_substeps": opts.vbd_substeps,
        "vbd_contact_ke": opts.vbd_contact_ke,
        "backends": {},
    }
    for backend in opts.backends():
        if backend == "vbd" and opts.vbd_reference:
            out["backends"]["vbd"] = reference_backend(opts.vbd_reference, out, names)
            continue
        out["backends"][backend] = run_backend(
            cloth_cfg, opts.sim(backend), names, opts.time_scales, lengths_1, settle, opts.workers
        )
    refined = SimCfg(device=opts.device, **REFINED)
    out["xpbd_refined"] = run_backend(
        cloth_cfg, refined, names, opts.time_scales, lengths_1, settle, opts.workers
    )
    out["xpbd_refined"]["sim"] = REFINED
    k = len(opts.time_scales)
    out["refinement"] = gaps(out["backends"]["xpbd"]["motions"], out["xpbd_refined"]["motions"], k)
    if len(out["backends"]) == 2:
        out |= gaps(out["backends"]["xpbd"]["motions"], out["backends"]["vbd"]["motions"], k)
    return out


def fidelity_summary(fid: dict) -> list[str]:
    """Human-readable lines of a fidelity result."""
    lines = []
    for name, r in fid["backends"].items():
        d = r["difficulty"]
        lines.append(
            f"{name} best fixed motion {d['best_motion']}: coverage {d['mean_coverage']:.3f} "
            f"spread {d['spread']:.3f}; length-aware {d['length_aware_mean']:.3f}"
        )
    ref = fid["refinement"]
    lines.append(
        f"xpbd {REFINED} vs default: nominal {ref['max_coverage_gap_points']:.1f}, "
        f"ensemble mean {ref['max_ensemble_gap_points']:.1f} points"
    )
    if "max_coverage_gap_points" in fid:
        lines.append(
            f"max xpbd-vbd coverage gap: nominal {fid['max_coverage_gap_points']:.1f}, ensemble mean "
            f"{fid['max_ensemble_gap_points']:.1f} points"
        )
        se = fid.get("motion_mean_gap_se_points", {})
        for name, g in fid["motion_mean_gap_points"].items():
            err = f" +- {se[name]:.1f}" if se.get(name) is not None else ""
            lines.append(f"  {name}: mean gap {g:+.1f}{err} points")
    return lines


CONVERGENCE_RUNS: dict[str, dict] = {
    "16x1": {"iterations": 1},
    "16x2": {"iterations": 2},
    "16x4": {"iterations": 4},
    "16x8": {"iterations": 8},
    "32x1": {"substeps": 32, "iterations": 1},
    "32x2": {"substeps": 32, "iterations": 2},
    "64x1": {"substeps": 64, "iterations": 1},
    "32x8": {"substeps": 32, "iterations": 8},
}
"""xpbd solver settings (substeps x iterations per frame) of ``convergence``; the last is the
reference. Substeps stop at 64: at 128 the ground friction's per-substep correction,
mu g dt^2 = 2e-8 m, is below float32's resolution of x and y at 0.5-1 m (6e-8 m), so friction rounds
away (measured: the 0.575 m slow lay-down then ends at 0.67 against 1.00 at 16 and 64 substeps); at 64
substeps it is 1.4 ulps."""


def convergence_section(opts) -> dict:
    """The xpbd suite per ``CONVERGENCE_RUNS`` setting: simulation cost and gaps to the finest one."""
    names, lengths_1, settle = _suite_plan(opts, quick_motions=1)
    runs = dict(list(CONVERGENCE_RUNS.items())[:2]) if opts.quick else CONVERGENCE_RUNS
    out: dict = {"reference": list(runs)[-1], "runs": {}}
    for name, kw in runs.items():
        sim = SimCfg(device=opts.device, **kw)
        r = run_backend(ClothCfg(), sim, names, opts.time_scales, lengths_1, settle, opts.workers)
        out["runs"][name] = {"sim": kw, "sim_wall_s": r["sim_wall_s"], "motions": r["motions"]}
    ref = out["runs"][out["reference"]]["motions"]
    for r in out["runs"].values():
        r["gap_to_reference"] = gaps(r["motions"], ref, len(opts.time_scales))
    return out


def convergence_summary(res: dict) -> list[str]:
    """One line per setting: cost and the largest ensemble-mean gap to the reference."""
    base = next(iter(res["runs"].values()))["sim_wall_s"]
    return [
        f"xpbd {name:9s} cost {r['sim_wall_s'] / base:4.2f}x  max ensemble gap to {res['reference']} "
        f"{r['gap_to_reference']['max_ensemble_gap_points']:.1f} points"
        for name, r in res["runs"].items()
    ]

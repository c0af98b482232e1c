"""``clothfling reproduce`` and ``clothfling report``: train (or take) runs of each method and seed,
evaluate them on the same cloths, and write REPORT.md and results.json.

Everything is restartable: a run that already reached its last iteration is not retrained, a partial
run is resumed from its last checkpoint, an eval.json made from a run's latest checkpoint on the same
cloths is reused, and every result file is written atomically. ``report`` is the same minus training,
for run folders trained elsewhere (the shipped ``policies/<method>[-s<seed>]``).
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

from clothfling.atomic import atomic_write_text
from clothfling.config import ABLATIONS, ConfigError, EvalCfg, TrainCfg, ablation_of, with_ablation
from clothfling.eval.breakdown import has_materials, material_section
from clothfling.eval.evaluate import (
    EVAL_VERSION,
    FIG_LENGTHS,
    evaluate,
    physics_of,
    provenance,
    record_rollout,
)
from clothfling.eval.report import eval_markdown, length_table, physics_text, table_i, table_ii
from clothfling.eval.results import read_results, write_results
from clothfling.eval.seeds import comparisons, pool
from clothfling.eval.showcase import SHIPPED_FULL, showcase_lines
from clothfling.eval.tables import comparison_table, ordering_lines, per_seed_table, seeds_caption
from clothfling.rl.checkpoint import load_config, resolve_checkpoint, trained_iterations
from clothfling.rl.train import train
from clothfling.runlock import holding

METHOD_ORDER = ABLATIONS
EVAL_NAME = "eval.json"

Runs = dict[str, dict[int, Path]]
"""Run folders by method, then training seed."""


def train_or_resume(cfg: TrainCfg, run_dir: Path, progress: bool) -> None:
    """Train ``run_dir`` to ``cfg.iterations``; resume a partial run; skip a finished one."""
    if run_dir.is_dir() and trained_iterations(run_dir) >= cfg.iterations:
        return
    train(cfg, run_dir, resume=run_dir.is_dir() and (run_dir / "config.json").is_file(), progress=progress)


def with_seed(cfg: TrainCfg, seed: int) -> TrainCfg:
    """``cfg`` trained from ``seed``: torch and the env's training cloths, as ``clothfling train --seed``."""
    return dataclasses.replace(cfg, seed=seed, env=dataclasses.replace(cfg.env, seed=seed))


def cfg_for(cfg: TrainCfg, method: str) -> TrainCfg:
    """``cfg`` as ablation ``method`` (``config.with_ablation``)."""
    return dataclasses.replace(cfg, env=with_ablation(cfg.env, method))


def stale_reason(saved, run_dir: Path, ev: EvalCfg) -> str | None:
    """Why a stored eval is not ``run_dir``'s latest checkpoint on ``ev``'s cloths, or None if it is.

    Matched on the checkpoint's SHA-256 (not its name: a retrained ``model_399.pt`` differs) and the
    run's resolved env config's, the cloth count, the eval seed and the eval version."""
    if not isinstance(saved, dict) or "per_cloth" not in saved:
        return "no readable eval"
    if saved.get("eval_version") != EVAL_VERSION:
        return f"eval version {saved.get('eval_version')}, not {EVAL_VERSION}"
    if (saved.get("n_cloths"), saved.get("seed")) != (ev.n_cloths, ev.seed):
        return f"{saved.get('n_cloths')} cloths of seed {saved.get('seed')}, not {ev.n_cloths} of {ev.seed}"
    want = provenance(load_config(run_dir), resolve_checkpoint(run_dir)[1])
    for key, value in want.items():
        if saved.get(key) != value:
            return f"another {key.removesuffix('_sha256')} (SHA-256 differs or is not recorded)"
    return None


def eval_or_reuse(run_dir: Path, ev: EvalCfg) -> dict:
    """``run_dir``'s eval.json when it is exactly the run's latest checkpoint and env on ``ev``'s cloths
    (``stale_reason``), else a new evaluation, written there; says which when it re-evaluates a file.
    The file sits beside the checkpoints, where ``checkpoints`` and ``load_config`` never look."""
    path = run_dir / EVAL_NAME
    try:
        saved = read_results(path) if path.is_file() else None
    except (ValueError, OSError):  # a truncated, corrupt or half-copied eval is evaluated again
        saved = None
    reason = stale_reason(saved, run_dir, ev)
    if reason is None:
        _page_of(saved, path)
        return saved
    if path.exists():
        print(f"clothfling: {path}: {reason}; evaluating again", file=sys.stderr)
    result = evaluate(run_dir, ev)
    write_results(result, path)
    return result


def _page_of(saved: dict, path: Path) -> None:
    """Rewrite the Markdown page of a reused eval when it is missing or not that eval's: a kill between
    the writes of eval.json and eval.md leaves the page absent (or the previous eval's) for good."""
    page, text = path.with_suffix(".md"), eval_markdown(saved)
    if not page.is_file() or page.read_text(encoding="utf-8", errors="replace") != text:
        atomic_write_text(page, text)


def group_runs(run_dirs: list[Path]) -> Runs:
    """Run folders by their config's ablation (``config.ablation_of``) and training seed, in the paper's
    order."""
    runs: Runs = {}
    for run_dir in run_dirs:
        cfg = load_config(run_dir)
        method = ablation_of(cfg.env)
        by_seed = runs.setdefault(method, {})
        if cfg.seed in by_seed:
            other = by_seed[cfg.seed]
            raise ConfigError(f"{other} and {run_dir} are both {method} seed {cfg.seed}: pass one")
        by_seed[cfg.seed] = run_dir
    order = sorted(runs, key=lambda m: METHOD_ORDER.index(m) if m in METHOD_ORDER else len(METHOD_ORDER))
    return {m: dict(sorted(runs[m].items())) for m in order}


def write_figures(
    out: Path, runs: dict[str, Path], pooled: dict[str, dict], video: bool, showcase: Path | None = None
) -> list[str]:
    """Figs. 2-4, coverage vs length and (optionally) a video; returns Markdown lines that show them.

    ``runs``: one run folder per method (its first seed); Fig. 2 skips a folder without metrics.csv.
    ``pooled``: per method, ``per_cloth`` rows of every seed.
    """
    from clothfling.eval import figures
    from clothfling.eval.video import render_rollout

    curves = {m: r / "metrics.csv" for m, r in runs.items() if (r / "metrics.csv").is_file()}
    lines = []
    if curves:
        figures.fig2_learning_curves(curves, out / "fig2_learning.png")
        lines.append("![Fig. 2](fig2_learning.png)")
    figures.coverage_vs_length(pooled, out / "coverage_vs_length.png")
    lines.append("![coverage vs length](coverage_vs_length.png)")
    if has_materials({m: res["per_cloth"] for m, res in pooled.items()}):  # against density, stiffness
        figures.coverage_vs_material(pooled, out / "coverage_vs_material.png")
        lines.append("![coverage vs material](coverage_vs_material.png)")
    method = "full" if "full" in runs else next(iter(runs))
    cfg = load_config(runs[method])
    env = record_rollout(cfg, runs[method])
    tris = env.triangles
    kw = {"triangles": tris, "robot_cfg": cfg.env.robot}
    figures.fig3_rollout(env.recording, 0, out / "fig3_rollout.png", **kw)
    cov = env.last.coverage_height_aware.tolist()
    figures.fig4_envs(
        env.recording,
        list(range(len(FIG_LENGTHS))),
        env.lengths.tolist(),
        out / "fig4_envs.png",
        coverage=cov,
        **kw,
    )
    lines += [
        f"Fig. 2 shows each method's first training seed; Fig. 3 and 4 use `{runs[method]}`.",
        "![Fig. 3](fig3_rollout.png)",
        "![Fig. 4](fig4_envs.png)",
    ]
    if video:
        render_rollout(env.recording, cfg.env.robot, out / "rollout.mp4", envs=(0, 3), triangles=tris)
        lines.append("Video of the shortest and longest cloth: [rollout.mp4](rollout.mp4)")
    rows = pooled[method]["per_cloth"]
    fling_frac = sum(bool(r.get("fling")) for r in rows) / len(rows)
    return lines + showcase_lines(out, runs[method], showcase, fling_frac, video)


def _runs_lines(runs: Runs, ev: EvalCfg) -> str:
    """Which runs the report is made of: each method's training budget, seeds and folders."""
    lines = []
    for method, by_seed in runs.items():
        cfg = load_config(next(iter(by_seed.values())))
        folders = ", ".join(f"`{d}`" for d in by_seed.values())
        physics = physics_text(physics_of(cfg.env))
        lines.append(
            f"- {method}: {cfg.iterations} PPO iterations x {cfg.env.num_envs} envs x "
            f"{cfg.ppo.num_steps_per_env} steps, training seeds {', '.join(map(str, by_seed))} ({folders}); "
            f"physics: {physics}"
        )
    same = "the same for every method and seed"
    return "\n".join(lines) + f"\n\nEvaluated on {ev.n_cloths} unseen cloths (eval seed {ev.seed}), {same}."


def write_report(
    out: Path, runs: Runs, ev: EvalCfg, *, video: bool = True, showcase: Path | None = None
) -> Path:
    """Evaluate (or reuse) every run, write results.json and REPORT.md in ``out``; returns REPORT.md.

    results.json maps each method to ``seeds.pool`` of its seeds; ``full`` also holds ``versus``,
    its differences from every other method (``seeds.comparisons``). ``showcase``: a shipped run whose
    fling the report also shows when the report's own full run flings none (``eval.showcase``).
    """
    out.mkdir(parents=True, exist_ok=True)
    evals = {m: {s: eval_or_reuse(d, ev) for s, d in by_seed.items()} for m, by_seed in runs.items()}
    results = {m: pool(e) for m, e in evals.items()}
    versus = comparisons(evals)
    if versus:
        results["full"]["versus"] = versus
    atomic_write_text(out / "results.json", json.dumps(results, indent=2))
    rows = {m: {"per_cloth": [r for ev_ in e.values() for r in ev_["per_cloth"]]} for m, e in evals.items()}
    report = [
        f"# clothfling reproduction: {', '.join(runs)}",
        _runs_lines(runs, ev),
        "## Table I — rewards on unseen cloths",
        seeds_caption(results),
        table_i(results),
        "The paper's Table I values cannot all be raw Eq. 12-15 terms (r_height = 1/(1+h) <= 1 is printed "
        "as 7.69), so compare trends between methods, not absolute values.",
        "## Table II — coverage on unseen cloths",
        table_ii(results),
        "## Per training seed",
        per_seed_table(results),
    ]
    if versus:
        report += [
            "## full against the ablations",
            "Differences of means on the same cloths. Over seeds: mean ± s.e. of the per-seed differences "
            "(paired by seed); per cloth: mean ± s.e. of the per-cloth differences on one seed. "
            "The paper's gaps: r_T from its Table I terms summed, coverage [%] from Table II, corner-x "
            "as printed in Table I; only their signs are compared.",
            comparison_table(versus),
            *ordering_lines(versus),
        ]
    report += [
        "## Coverage vs cloth length (all seeds pooled)",
        *[f"### {m}\n\n{length_table(r)}" for m, r in rows.items()],
        *material_section({m: r["per_cloth"] for m, r in rows.items()}),
        "## Figures",
        *write_figures(out, {m: next(iter(d.values())) for m, d in runs.items()}, rows, video, showcase),
    ]
    path = out / "REPORT.md"
    atomic_write_text(path, "\n\n".join(report) + "\n")
    return path


def reproduce(
    cfg: TrainCfg,
    methods: tuple[str, ...],
    out: Path,
    ev: EvalCfg,
    *,
    seeds: tuple[int, ...] | None = None,
    video: bool = True,
    progress: bool = True,
    showcase: Path | None = SHIPPED_FULL,
) -> Path:
    """Train every method in ``methods`` for each seed (default: ``cfg.seed`` alone) as run folders
    ``{method}-s{seed}`` in ``out``, then ``write_report``; returns the path of REPORT.md. Holds
    ``out``'s lock throughout (each run folder's too, while it trains): one reproduce per folder."""
    runs: Runs = {}
    with holding(out):
        for method in methods:
            for seed in (cfg.seed,) if seeds is None else seeds:
                run_dir = out / f"{method}-s{seed}"
                seeded = cfg if seeds is None else with_seed(cfg, seed)
                train_or_resume(cfg_for(seeded, method), run_dir, progress)
                runs.setdefault(method, {})[seed] = run_dir
        return write_report(out, runs, ev, video=video, showcase=showcase)

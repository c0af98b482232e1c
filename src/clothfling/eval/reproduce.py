"""``clothfling reproduce``: train the three methods, evaluate them on the same cloths, write REPORT.md.

Everything is restartable: a method whose run already reached its last iteration is not retrained, a
partial run is resumed from its last checkpoint, and every result file is written atomically.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import torch

from clothfling.atomic import atomic_write_text
from clothfling.config import EvalCfg, TrainCfg
from clothfling.eval.evaluate import evaluate, run_policy, write_results
from clothfling.eval.report import length_table, table_i, table_ii
from clothfling.rl.checkpoint import checkpoints
from clothfling.rl.train import train

FIG_LENGTHS = (0.45, 0.53, 0.62, 0.70)  # four cloths for Fig. 4 and the video, shortest to longest
RECORD_EVERY = 4  # frames: 120 Hz / 4 = 30 fps


def train_or_resume(cfg: TrainCfg, run_dir: Path, progress: bool) -> None:
    """Train ``run_dir`` to ``cfg.iterations``; resume a partial run; skip a finished one."""
    found = checkpoints(run_dir) if run_dir.is_dir() else []
    if found and found[-1][0] + 1 >= cfg.iterations:
        return
    train(cfg, run_dir, resume=run_dir.is_dir() and (run_dir / "config.json").is_file(), progress=progress)


def record_rollout(cfg: TrainCfg, run_dir: Path):
    """A recorded deterministic episode of the trained policy on the ``FIG_LENGTHS`` cloths."""
    lengths = torch.tensor(FIG_LENGTHS, dtype=torch.float64)
    return run_policy(cfg, lengths, checkpoints(run_dir)[-1][1], RECORD_EVERY)


def write_figures(
    out: Path, runs: dict[str, Path], results: dict[str, dict], cfg: TrainCfg, video: bool
) -> list[str]:
    """Figs. 2-4, coverage vs length and (optionally) a video; returns Markdown lines that show them."""
    from clothfling.eval import figures
    from clothfling.eval.video import render_rollout

    figures.fig2_learning_curves({m: r / "metrics.csv" for m, r in runs.items()}, out / "fig2_learning.png")
    figures.coverage_vs_length(results, out / "coverage_vs_length.png")
    lines = ["![Fig. 2](fig2_learning.png)", "![coverage vs length](coverage_vs_length.png)"]
    method = "full" if "full" in runs else next(iter(runs))
    env = record_rollout(cfg_for(cfg, method), runs[method])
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
        f"Fig. 3 and 4 use the `{method}` policy.",
        "![Fig. 3](fig3_rollout.png)",
        "![Fig. 4](fig4_envs.png)",
    ]
    if video:
        render_rollout(env.recording, cfg.env.robot, out / "rollout.mp4", envs=(0, 3), triangles=tris)
        lines.append("Video of the shortest and longest cloth: [rollout.mp4](rollout.mp4)")
    return lines


def cfg_for(cfg: TrainCfg, method: str) -> TrainCfg:
    return dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, method=method))


def reproduce(
    cfg: TrainCfg,
    methods: tuple[str, ...],
    out: Path,
    ev: EvalCfg,
    *,
    video: bool = True,
    progress: bool = True,
) -> Path:
    """Train, evaluate and report every method in ``methods``; returns the path of REPORT.md."""
    out.mkdir(parents=True, exist_ok=True)
    runs = {m: out / f"{m}-s{cfg.seed}" for m in methods}
    results: dict[str, dict] = {}
    for method, run_dir in runs.items():
        train_or_resume(cfg_for(cfg, method), run_dir, progress)
        result_path = run_dir / "eval.json"
        saved = json.loads(result_path.read_text()) if result_path.is_file() else None
        if saved is not None and saved["n_cloths"] == ev.n_cloths:
            results[method] = saved
        else:
            results[method] = evaluate(run_dir, ev)
            write_results(results[method], result_path)
    atomic_write_text(
        out / "results.json",
        json.dumps(
            {m: {k: v for k, v in r.items() if k != "per_cloth"} for m, r in results.items()}, indent=2
        ),
    )
    report = [
        f"# clothfling reproduction: {', '.join(methods)}",
        f"{cfg.iterations} PPO iterations x {cfg.env.num_envs} envs x {cfg.ppo.num_steps_per_env} steps, "
        f"seed {cfg.seed}; evaluated on {ev.n_cloths} unseen cloths (seed {ev.seed}), same for all.",
        "## Table I — rewards on unseen cloths (ours: mean ± std; the paper's as printed)",
        table_i(results),
        "The paper's Table I values cannot all be raw Eq. 12-15 terms (r_height = 1/(1+h) <= 1 is printed "
        "as 7.69), so compare trends between methods, not absolute values.",
        "## Table II — coverage on unseen cloths",
        table_ii(results),
        "## Coverage vs cloth length",
        *[f"### {m}\n\n{length_table(r)}" for m, r in results.items()],
        "## Figures",
        *write_figures(out, runs, results, cfg, video),
    ]
    path = out / "REPORT.md"
    atomic_write_text(path, "\n\n".join(report) + "\n")
    return path

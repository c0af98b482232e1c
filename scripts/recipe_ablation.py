"""One row of the training-recipe ablation (issue 15 item 2): train a variant of ``quick``, evaluate it.

    python scripts/recipe_ablation.py VARIANT [--iterations N] [--cloths 100] [--runs runs/recipe]
    python scripts/recipe_ablation.py --table          # the Markdown table of every finished row

Each variant changes one lever of the ``quick`` preset (or stacks levers on a named parent), never the
reward, the limits or the metrics. The variants before the physics was named ran with the drag-lift
air model (``cloth.air``), and their root keeps it; the ``paper-*`` variants run in the paper's physics
(air off, ``presets.PAPER_AIR``). The run folder ``runs/recipe/VARIANT`` resumes if it was killed; the
row (eval summary on the same unseen cloths as every other row) is written atomically to
``docs/data/recipe/VARIANT.json``.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import torch

from clothfling.atomic import atomic_write_text
from clothfling.config import EvalCfg, TrainCfg
from clothfling.eval.evaluate import evaluate
from clothfling.eval.reproduce import train_or_resume, with_seed
from clothfling.presets import FLING_X_RANGE, train_preset

ROWS = Path("docs/data/recipe")


def _dmp(cfg: TrainCfg, **kw) -> TrainCfg:
    return replace(cfg, env=replace(cfg.env, dmp=replace(cfg.env.dmp, **kw)))


def _ppo(cfg: TrainCfg, **kw) -> TrainCfg:
    return replace(cfg, ppo=replace(cfg.ppo, **kw))


def _neutral(cfg: TrainCfg) -> TrainCfg:
    """Zero action = box centre for start and goal (zero weights, mid tau): no motion is preferred."""
    (x0, x1), (z0, z1) = cfg.env.dmp.x_range, cfg.env.dmp.z_range
    centre = ((x0 + x1) / 2, (z0 + z1) / 2)
    return _dmp(cfg, y0_zero=centre, g_zero=centre)


def _air(cfg: TrainCfg, air: str) -> TrainCfg:
    return replace(cfg, env=replace(cfg.env, cloth=replace(cfg.env.cloth, air=air)))


VARIANTS = {
    "quick": ("", "the quick preset as it was, with the drag-lift air model", lambda c: _air(c, "drag-lift")),
    "neutral": ("quick", "neutral zero action (box centre for start and goal)", _neutral),
    "std1": ("quick", "initial action std 1.0 (0.5)", lambda c: _ppo(c, init_std=1.0)),
    "neutral-std1": ("neutral", "neutral zero action + initial std 1.0", lambda c: _ppo(c, init_std=1.0)),
    "adaptive-kl": (
        "quick",
        "the paper's adaptive-KL schedule (desired KL 0.01, lr 5e-4 start)",
        lambda c: _ppo(c, schedule="adaptive", learning_rate=5e-4),
    ),
    "wide-box": (
        "quick",
        "DMP box x in [-0.20, 0.55] (0.35): goals past the old front edge",
        lambda c: _dmp(c, x_range=FLING_X_RANGE),
    ),
    "long": ("wide-box", "fling, 2x the episodes", lambda c: replace(c, iterations=200)),
    "long4": ("wide-box", "fling, 4x the episodes", lambda c: replace(c, iterations=400)),
    "fling-std1": ("wide-box", "fling preset + initial std 1.0", lambda c: _ppo(c, init_std=1.0)),
    "fling-std1-cap3": (
        "fling-std1",
        "fling-std1, placements needing > 3x their time rejected (env.max_time_scale 3, safety penalty)",
        lambda c: replace(c, env=replace(c.env, max_time_scale=3.0)),
    ),
    "fling-adaptive-kl": (
        "wide-box",
        "wide-box, the paper's adaptive-KL schedule (desired KL 0.01, lr 5e-4 start)",
        lambda c: _ppo(c, schedule="adaptive", learning_rate=5e-4),
    ),
    "long8": ("long4", "long4, 8x the episodes (long4 resumed)", lambda c: replace(c, iterations=800)),
    "fling-envs128": (
        "long4",
        "long4 with 128 envs (128 lengths per update; 51,200 episodes)",
        lambda c: replace(c, env=replace(c.env, num_envs=128)),
    ),
    "fling-resample": (
        "long4",
        "long4, new cloth lengths every 10 episodes (probe_mode resample; once keeps 32)",
        lambda c: replace(c, env=replace(c.env, probe_mode="resample", resample_every=10)),
    ),
    "fling-std025": (
        "long4",
        "long4, initial action std 0.25 (0.5): a finer mean late in training",
        lambda c: _ppo(c, init_std=0.25),
    ),
    "fling-anneal": (
        "long4",
        "long4, action std not learned but annealed linearly 0.5 -> 0.05 (ppo.final_std)",
        lambda c: _ppo(c, final_std=0.05),
    ),
    "fling-lr-linear": (
        "long4",
        "long4, learning rate falling linearly 3e-4 -> 0 (ppo.schedule linear, CleanRL's anneal_lr)",
        lambda c: _ppo(c, schedule="linear"),
    ),
    "fling-lr-linear-s1": ("fling-lr-linear", "fling-lr-linear, seed 1", lambda c: with_seed(c, 1)),
    "fling-lr-linear-s2": ("fling-lr-linear", "fling-lr-linear, seed 2", lambda c: with_seed(c, 2)),
    "fling-oracle": (
        "long4",
        "long4 observing the true length (and material) beside the probe (env.observation oracle)",
        lambda c: replace(c, env=replace(c.env, observation="oracle")),
    ),
    "fling-reach": (
        "long4",
        "long4, reach curriculum: the box front edge rising 0.35 -> 0.55 m over iterations 0-299",
        lambda c: replace(c, curriculum_front=0.35, curriculum_iterations=300),
    ),
    "fling-resample-lr-linear": (
        "fling-resample",
        "fling-resample with the learning rate falling linearly 3e-4 -> 0 (the two best levers)",
        lambda c: _ppo(c, schedule="linear"),
    ),
    "fling-nolimits": (
        "long4",
        "long4 with the Panda limits out of the loop (env.limits off): a diagnostic, not a recipe",
        lambda c: replace(c, env=replace(c.env, limits="off")),
    ),
    "fling-nolimits-s1": ("fling-nolimits", "fling-nolimits, seed 1", lambda c: with_seed(c, 1)),
    "fling-nolimits-s2": ("fling-nolimits", "fling-nolimits, seed 2", lambda c: with_seed(c, 2)),
    "fling-batch4": (
        "long4",
        "long4 with 4 episodes per env per update (128 samples, 100 updates; 32, 400)",
        lambda c: replace(_ppo(c, num_steps_per_env=4), iterations=100),
    ),
    "paper-long4": (
        "",
        "the fling preset in the paper's physics (air off, full Panda limits in the loop)",
        lambda c: train_preset("fling"),
    ),
    "paper-limits3": (
        "paper-long4",
        "paper-long4, limits curriculum: placements may run 3x as fast as the Panda allows (velocity"
        " limits x3, acceleration x9), falling linearly to the Panda's own over iterations 0-249",
        lambda c: replace(c, limits_curriculum_start=3.0, limits_curriculum_iterations=250),
    ),
    "paper-velocity3": (
        "paper-limits3",
        "paper-limits3 with joint position and velocity limits only in the loop (env.limits velocity,"
        " what a PhysX articulation enforces; acceleration unbounded)",
        lambda c: replace(c, env=replace(c.env, limits="velocity")),
    ),
    "fling-lr1e-3": (
        "wide-box",
        "fling preset, learning rate 1e-3 (3e-4)",
        lambda c: _ppo(c, learning_rate=1e-3),
    ),
}


def variant_cfg(name: str) -> TrainCfg:
    """The TrainCfg of ``name``: its parent's with its one change applied."""
    if name not in VARIANTS:
        raise SystemExit(f"variant = {name!r} is not allowed; choose one of {', '.join(VARIANTS)}")
    parent, _, change = VARIANTS[name]
    return change(variant_cfg(parent) if parent else train_preset("quick"))


def run_row(name: str, iterations: int | None, cloths: int, runs: Path) -> dict:
    """Train (or resume) the variant, evaluate its last checkpoint, write and return its row."""
    cfg = variant_cfg(name)
    if iterations is not None:
        cfg = replace(cfg, iterations=iterations)
    out = runs / name
    train_or_resume(cfg, out, progress=False)
    ev = evaluate(out, EvalCfg(n_cloths=cloths))
    ev.pop("per_cloth")
    row = {
        "variant": name,
        "change": VARIANTS[name][1],
        "episodes": cfg.iterations * cfg.env.num_envs * cfg.ppo.num_steps_per_env,
        "eval": ev,
    }
    ROWS.mkdir(parents=True, exist_ok=True)
    atomic_write_text(ROWS / f"{name}.json", json.dumps(row, indent=2))
    return row


def row_line(r: dict) -> str:
    """One Markdown table line of a row."""
    e = r["eval"]
    cov, d, rt = e["coverage"]["height_aware"], e["diagnostics"], e["rewards"]["total"]["raw"]["mean"]
    return (
        f"| {r['variant']} | {r['change']} | {r['episodes']} | {rt:.2f} | {100 * cov['mean']:.1f} | "
        f"{100 * cov['frac_above_80']:.0f} | "
        f"{e['rewards']['corner_x']['raw']['mean']:.3f} | {100 * d['fling_frac']:.0f} | "
        f"{d['peak_tcp_speed']['mean']:.2f} |"
    )


def table() -> str:
    """The Markdown table of every finished row."""
    head = [
        "| variant | change | episodes | r_T | coverage [%] | > 80 % [%] | corner-x [m] | fling [%] "
        "| peak TCP [m/s] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    return "\n".join(head + [row_line(json.loads(p.read_text())) for p in sorted(ROWS.glob("*.json"))])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("variant", nargs="?")
    p.add_argument("--iterations", type=int, default=None)
    p.add_argument("--cloths", type=int, default=100)
    p.add_argument("--runs", type=Path, default=Path("runs/recipe"))
    p.add_argument("--table", action="store_true")
    a = p.parse_args()
    if a.table:
        print(table())
        return
    torch.set_num_threads(1)
    row = run_row(a.variant, a.iterations, a.cloths, a.runs)
    print(row_line(row))


if __name__ == "__main__":
    main()

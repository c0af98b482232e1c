"""The shipped policy's fling beside a short run's report (issue 32 item 5).

The README's main job trains for minutes; in the paper's physics that budget may not fling yet. Its
REPORT.md and video then also show the shipped full policy's rollout on the same four cloths in the
same physics, labelled as the shipped policy and not the run's own.
"""

from __future__ import annotations

from pathlib import Path

from clothfling.rl.checkpoint import load_config

SHIPPED_FULL = Path("policies/full")
"""The shipped full policy the main job's report shows when its own run does not fling."""


def showcase_lines(
    out: Path, own: Path, shipped: Path | None, own_fling_frac: float, video: bool
) -> list[str]:
    """Markdown lines (and showcase_fig3.png, showcase_rollout.mp4 in ``out``) of ``shipped``'s rollout,
    when the run ``own`` flung no evaluated cloth and ``shipped`` is a run folder in ``own``'s physics
    whose rollout flings; none otherwise."""
    from clothfling.eval.evaluate import physics_of, record_rollout

    if shipped is None or own_fling_frac > 0 or not (shipped / "config.json").is_file():
        return []
    if shipped.resolve() == own.resolve():
        return []
    own_cfg, cfg = load_config(own), load_config(shipped)
    if physics_of(cfg.env) != physics_of(own_cfg.env):
        return []
    from clothfling.eval import figures
    from clothfling.eval.video import render_rollout

    env = record_rollout(cfg, shipped)
    flung = int(env.last.fling.sum())
    if flung == 0:
        return []
    kw = {"triangles": env.triangles, "robot_cfg": cfg.env.robot}
    figures.fig3_rollout(env.recording, 0, out / "showcase_fig3.png", **kw)
    episodes = cfg.iterations * cfg.env.num_envs * cfg.ppo.num_steps_per_env
    lines = [
        "## The shipped full policy's fling (not this run's)",
        f"This run's full policy flung none of its evaluation cloths (fling flag on 0 %). For comparison, "
        f"the **shipped** full policy `{shipped}` ({episodes:,} training episodes, the same physics) on the "
        f"same four cloths: fling flag on {flung} of {len(env.lengths)}, coverage "
        + ", ".join(f"{c * 100:.1f} %" for c in env.last.coverage_height_aware.tolist())
        + ".",
        "![shipped policy, Fig. 3](showcase_fig3.png)",
    ]
    if video:
        path = out / "showcase_rollout.mp4"
        render_rollout(env.recording, cfg.env.robot, path, envs=(0, 3), triangles=env.triangles)
        lines.append(f"Video of the shipped policy (shortest and longest cloth): [{path.name}]({path.name})")
    return lines

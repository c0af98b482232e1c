"""Named presets: values of the config dataclasses, never copies of code.

``ci`` runs in seconds for tests, ``quick`` fits a 2-core laptop (<= 20 min of training), ``fling`` is
``quick`` with the DMP box widened forward and 4x the episodes (the recipe issue 15 measured,
docs/recipe.md; a limits curriculum, ``TrainCfg.limits_curriculum_start``, is an option, not part of it:
under the full Panda limits it did not keep its fling, issue 32), ``paper`` is the paper's setup
(Section V-A: 64 envs x 16 steps, 8 epochs x 8 mini-batches, 16,000 iterations). ``variety`` is
``fling`` at ``quick``'s 3,200 episodes on cloths of randomised materials (``config.material``), redrawn
with new lengths every ``resample_every`` episodes (``probe_mode = "resample"``), so training meets many
materials, not ``num_envs`` of them (docs/materials.md). ``headline`` is ``fling`` with joint velocity
limits and a limits curriculum, the recipe of the headline set in the paper's physics (issue 32), and
``variety-fling`` is ``headline`` on ``variety``'s randomised materials (issue 38).
The baselines are the same presets through ``config.with_ablation`` (``EnvCfg.method``, or the
material mode or observation for single-material and oracle).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

from clothfling.config import METHOD_REGISTRY, EnvCfg, MaterialCfg, PpoCfg, SimCfg, TrainCfg
from clothfling.config.registry import Entry, pick

PAPER_AIR = "off"
"""``cloth.air`` of the paper's task presets (ci, quick, fling, paper): no aerodynamic force, what the
paper's PhysX particle cloth had unless its authors set drag or lift (docs/physics.md). ``variety``
keeps the drag-lift model its material ablation was made in: without air, density hardly matters."""

FLING_X_RANGE = (-0.20, 0.55)
"""The ``fling`` preset's DMP box in x [m] (world): starts and goals up to 0.55 m ahead of the bases
(``quick``: 0.35), within the arms' reach below z ~0.6 m. Measured (docs/recipe.md): the one lever of
those tried that moved the cloth farther out at full coverage in 3,200 episodes."""
FLING_ITERATIONS = 400
"""``fling``'s PPO iterations (12,800 episodes): 4x ``quick``'s placed the cloth 0.04-0.05 m farther
out in the recipe ablation (``long4`` against ``wide-box``, docs/recipe.md)."""
VARIETY_RESAMPLE_EVERY = 10
"""Episodes between redraws in ``variety``: 100 iterations x 1 step see 10 draws of 32 cloths."""
VARIETY_ITERATIONS = 100
"""``variety``'s PPO iterations: the budget its shipped ablation (policies/variety) was trained with."""
HEADLINE_LIMITS = "velocity"
"""``headline``'s ``env.limits``: joint velocity limits only, what a PhysX articulation enforces, since
the fling frontier finds no flat fling at >= 0.80 m on every length within the full limits (issue 32)."""
HEADLINE_CURRICULUM = (3.0, 250)
"""``headline``'s limits curriculum (start speed-up, ramp iterations): placements may first run 3x as
fast as the limits allow, where PPO finds flings, and reach the limits at iteration 250 of 400."""


def env_preset(name: str) -> EnvCfg:
    """The FlingEnv config of preset ``name``."""
    return train_preset(name).env


def _ci() -> TrainCfg:
    return TrainCfg(
        env=EnvCfg(num_envs=4, sim=SimCfg(substeps=8, iterations=1)),
        ppo=PpoCfg(num_steps_per_env=1, num_mini_batches=2, num_learning_epochs=2),
        iterations=2,
        save_every=1,
    )


def _quick() -> TrainCfg:
    # The paper's adaptive-KL schedule with 55-D actions drives the lr to RSL-RL's floor (1e-5) within
    # the first iteration (measured), which a 2-core budget cannot afford; quick uses a fixed 3e-4.
    return TrainCfg(
        env=EnvCfg(num_envs=32),
        ppo=PpoCfg(
            num_steps_per_env=1,
            num_mini_batches=4,
            num_learning_epochs=5,
            schedule="fixed",
            learning_rate=3e-4,
        ),
        iterations=100,
        save_every=10,
    )


def _fling() -> TrainCfg:
    quick = _quick()
    env = replace(quick.env, dmp=replace(quick.env.dmp, x_range=FLING_X_RANGE))
    return replace(quick, env=env, iterations=FLING_ITERATIONS)


def _variety() -> TrainCfg:
    fling = _fling()
    env = replace(
        fling.env,
        probe_mode="resample",
        resample_every=VARIETY_RESAMPLE_EVERY,
        material=MaterialCfg(mode="random"),
        cloth=replace(fling.env.cloth, air="drag-lift"),
    )
    return replace(fling, env=env, iterations=VARIETY_ITERATIONS)


def _headline() -> TrainCfg:
    fling = _in_paper_air(_fling)()
    start, ramp = HEADLINE_CURRICULUM
    env = replace(fling.env, limits=HEADLINE_LIMITS)
    return replace(fling, env=env, limits_curriculum_start=start, limits_curriculum_iterations=ramp)


def _variety_fling() -> TrainCfg:
    headline = _headline()
    variety = _variety().env
    env = replace(
        headline.env,
        probe_mode=variety.probe_mode,
        resample_every=variety.resample_every,
        material=variety.material,
    )
    return replace(headline, env=env)


def _paper() -> TrainCfg:
    return TrainCfg(env=EnvCfg(num_envs=64), ppo=PpoCfg(), iterations=16000, save_every=50)


def _in_paper_air(build: Callable[[], TrainCfg]) -> Callable[[], TrainCfg]:
    """``build`` with ``cloth.air = PAPER_AIR``."""

    def built() -> TrainCfg:
        cfg = build()
        return replace(cfg, env=replace(cfg.env, cloth=replace(cfg.env.cloth, air=PAPER_AIR)))

    return built


REGISTRY: dict[str, Entry] = {
    "ci": Entry(_in_paper_air(_ci), "seconds: 4 envs, 2 iterations, for the tests"),
    "quick": Entry(_in_paper_air(_quick), "a 2-core laptop: 32 envs, 100 iterations, 3,200 episodes"),
    "fling": Entry(
        _in_paper_air(_fling), "quick with the DMP box widened forward, 400 iterations, 12,800 episodes"
    ),
    "paper": Entry(_in_paper_air(_paper), "the paper's Section V-A: 64 envs x 16 steps, 16,000 iterations"),
    "variety": Entry(_variety, "fling at 3,200 episodes on randomised materials, with the drag-lift air"),
    "headline": Entry(
        _headline, "fling with joint velocity limits and a limits curriculum (3x to 1x over 250 iterations)"
    ),
    "variety-fling": Entry(_variety_fling, "headline on randomised materials, resampled as in variety"),
}
"""The one list of presets; each builder makes that preset's ``TrainCfg``."""
PRESETS: tuple[str, ...] = tuple(REGISTRY)
REGISTRIES: dict[str, dict[str, Entry]] = {"presets": REGISTRY, "methods": METHOD_REGISTRY}
"""Every name a user picks a config by, presets then methods (``config.METHOD_REGISTRY``): what the
CLI's choices and help, ``clothfling config --list`` and the table in docs/reproduction.md read."""


def train_preset(name: str, method: str = "full") -> TrainCfg:
    """The full training config of preset ``name`` for ``method`` (``config.METHOD_REGISTRY``: full,
    static-start, single-length, single-material, oracle)."""
    build_method = pick("method", method, METHOD_REGISTRY).build
    cfg = pick("preset", name, REGISTRY).build()
    return replace(cfg, env=build_method(cfg.env))

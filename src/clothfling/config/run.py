"""Typed configuration of runs: PPO, training and evaluation (the layers above ``FlingEnv``).

Same conventions as ``clothfling.config``: frozen dataclasses that validate themselves and name the
field and the allowed range.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from clothfling.config.checks import ConfigError, check_choice, check_range
from clothfling.config.task import EnvCfg


@dataclass(frozen=True)
class PpoCfg:
    """RSL-RL PPO hyper-parameters (paper Section V-A)."""

    hidden_dims: tuple[int, ...] = (256, 128, 64)
    """Actor and critic MLP hidden sizes (ELU)."""
    init_std: float = 0.5
    """Initial action noise std in the policy's raw (pre-squash) action space."""
    final_std: float = 0.0
    """0: RSL-RL learns the action std. > 0: a fixed exploration schedule instead, the std falling
    linearly from init_std at the first iteration to final_std at the last, so that the late updates
    tune the mean at a noise fine enough to resolve a landing border of a few cm (recipe ablation)."""
    learning_rate: float = 5e-4
    schedule: Literal["adaptive", "fixed", "linear"] = "adaptive"
    """Learning-rate schedule: RSL-RL's adaptive (KL-targeted, the paper's) or fixed, or linear: from
    learning_rate at the first iteration down to 0 after the last (CleanRL's ``anneal_lr``), so that
    late updates stop moving a placement that sits on a landing border (recipe ablation)."""
    desired_kl: float = 0.01
    """Target KL of the adaptive learning-rate schedule."""
    clip_param: float = 0.2
    """Clip of the policy ratio and of the value update (raw reward units)."""
    num_learning_epochs: int = 8
    num_mini_batches: int = 8
    max_grad_norm: float = 1.0
    value_loss_coef: float = 1.0
    entropy_coef: float = 0.0
    num_steps_per_env: int = 16
    """Episodes (= env steps) per env between updates."""
    obs_normalization: bool = True
    """Running mean/std normalisation of the 92-dim observation (RSL-RL EmpiricalNormalization)."""
    reward_scale: float = 0.1
    """PPO sees r_T * reward_scale (logs stay raw): r_T ~ 10 would make the value clip (clip_param, in
    return units) a crawl, so returns are brought to O(1) as RSL-RL's defaults expect."""

    def __post_init__(self) -> None:
        if not self.hidden_dims or any(h < 1 for h in self.hidden_dims):
            raise ConfigError(f"ppo.hidden_dims = {self.hidden_dims!r}; allowed: non-empty, each >= 1")
        check_range("ppo.init_std", self.init_std, 0.0, 10.0, lo_open=True)
        check_range("ppo.final_std", self.final_std, 0.0, 10.0)
        check_range("ppo.learning_rate", self.learning_rate, 0.0, 1.0, lo_open=True)
        check_choice("ppo.schedule", self.schedule, ("adaptive", "fixed", "linear"))
        check_range("ppo.desired_kl", self.desired_kl, 0.0, 1.0, lo_open=True)
        check_range("ppo.clip_param", self.clip_param, 0.0, 1.0, lo_open=True)
        check_range("ppo.num_learning_epochs", self.num_learning_epochs, 1, 1000)
        check_range("ppo.num_mini_batches", self.num_mini_batches, 1, 1 << 16)
        check_range("ppo.max_grad_norm", self.max_grad_norm, 0.0, 1e6, lo_open=True)
        check_range("ppo.value_loss_coef", self.value_loss_coef, 0.0, 1e3)
        check_range("ppo.entropy_coef", self.entropy_coef, 0.0, 1.0)
        check_range("ppo.num_steps_per_env", self.num_steps_per_env, 1, 1 << 16)
        check_range("ppo.reward_scale", self.reward_scale, 0.0, 1e3, lo_open=True)


@dataclass(frozen=True)
class TrainCfg:
    """A training run: env, PPO, length and bookkeeping."""

    env: EnvCfg = field(default_factory=EnvCfg)
    ppo: PpoCfg = field(default_factory=PpoCfg)
    iterations: int = 16000
    """PPO iterations (each gathers num_envs x num_steps_per_env episodes)."""
    save_every: int = 50
    """Checkpoint interval [iterations]; a killed run loses at most this many."""
    seed: int = 0
    """Seed for torch (policy init and sampling); the env has its own seed."""
    curriculum_front: float = 0.0
    """0: off. Otherwise a reach curriculum [m]: the DMP box's front edge (env.dmp.x_range[1]) starts here
    and rises linearly to its configured value over the first curriculum_iterations iterations, so that
    the placement nears the landing's fold border from the flat side (recipe ablation)."""
    curriculum_iterations: int = 0
    """Iterations of the reach curriculum's ramp (used only when curriculum_front is not 0)."""

    limits_curriculum_start: float = 0.0
    """0: off. Otherwise a limits curriculum: ``env.limits_speedup`` starts here (> 1: placements may
    run that many times as fast as the Panda allows, where PPO finds flings) and falls linearly to 1
    (the Panda's own limits) over the first limits_curriculum_iterations iterations; later iterations,
    the final policy and every evaluation run within the full limits (issue 32 item 4)."""
    limits_curriculum_iterations: int = 0
    """Iterations of the limits curriculum's ramp (used only when limits_curriculum_start is not 0)."""

    def __post_init__(self) -> None:
        check_range("train.iterations", self.iterations, 1, 10**8)
        check_range("train.save_every", self.save_every, 1, 10**8)
        check_range("train.seed", self.seed, 0, 2**31 - 1)
        check_range("train.env.seed", self.env.seed, 0, 999_999)  # eval seeds are >= 1,000,000
        if self.curriculum_front != 0.0:
            dmp = self.env.dmp
            inner = max(dmp.y0_zero[0], dmp.g_zero[0])  # the zero action stays inside the box
            check_range("train.curriculum_front", self.curriculum_front, inner, dmp.x_range[1], lo_open=True)
            check_range("train.curriculum_iterations", self.curriculum_iterations, 1, self.iterations)
        if self.limits_curriculum_start != 0.0:
            check_range("train.limits_curriculum_start", self.limits_curriculum_start, 1.0, 100.0)
            check_range(
                "train.limits_curriculum_iterations", self.limits_curriculum_iterations, 1, self.iterations
            )
        batch = self.env.num_envs * self.ppo.num_steps_per_env
        if batch % self.ppo.num_mini_batches:
            raise ConfigError(
                f"env.num_envs x ppo.num_steps_per_env = {batch} must be divisible by "
                f"ppo.num_mini_batches = {self.ppo.num_mini_batches} (RSL-RL drops the remainder)"
            )


@dataclass(frozen=True)
class EvalCfg:
    """Evaluation on unseen cloths (paper Section VI-B)."""

    n_cloths: int = 500
    """Unseen cloths, evaluated in batches of ``batch_envs``."""
    seed: int = 1_000_003
    """Seed of the held-out lengths; disjoint from training seeds (which are < 1_000_000)."""
    batch_envs: int = 100
    """Envs simulated at once during evaluation."""

    def __post_init__(self) -> None:
        check_range("eval.n_cloths", self.n_cloths, 1, 10**6)
        check_range("eval.seed", self.seed, 1_000_000, 2**31 - 1)
        check_range("eval.batch_envs", self.batch_envs, 1, 1 << 20)

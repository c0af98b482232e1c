"""Gymnasium and Stable-Baselines3 front doors over ``FlingEnv`` (thin: no physics of their own).

Importing this module registers ``ClothFling-v0``::

    import gymnasium as gym
    import clothfling.gym  # noqa: F401
    envs = gym.make_vec("ClothFling-v0", num_envs=32, preset="quick")

Semantics (the paper's): one ``step`` is one whole placement episode. The observation (92,) float32 is
the probing observation of each env's cloth (``task.observations``; 98 with ``observation = oracle``),
the action (55,) float32 the raw DMP parameters: ``FlingEnv`` maps any finite reals into its DMP box
through sigmoids and tanh (``motion.dmp.decode_action``). The action space is the box [-ACTION_BOUND,
ACTION_BOUND]^55 (SB3 needs a finite one): at its edges every preset's map is within 0.2 % of
saturation, so nothing reachable is left out; values beyond it are still accepted. Every step terminates
every env (``terminated`` all True, ``truncated`` never), and the returned observation is already the
next episode's start (Gymnasium's same-step autoreset; it equals the last one unless the preset
resamples its cloths): ``info["final_obs"]`` holds the observation the finished episode started from.
``reset(seed=s)`` rebuilds the cloths from env seed ``s`` (the same lengths and materials every time);
``reset()`` keeps the current ones. ``info`` carries each env's coverage, fling flag and reward terms.
"""

from __future__ import annotations

import dataclasses

import gymnasium
import numpy as np
import torch
from gymnasium.vector import AutoresetMode, VectorEnv

from clothfling.config import EnvCfg
from clothfling.presets import train_preset
from clothfling.task.env import NUM_ACTIONS, FlingEnv

ENV_ID = "ClothFling-v0"
ACTION_BOUND = 10.0
"""Half-width of the action box: sigmoid(10 - 3.39) = 0.9986 at the presets' most shifted zero point."""


def env_config(num_envs: int, preset: str = "quick", method: str = "full", seed: int = 0, **env) -> EnvCfg:
    """The ``preset``'s ``EnvCfg`` for ``method`` with ``num_envs``, ``seed`` and any other ``EnvCfg``
    field given by keyword (e.g. ``limits="velocity"``), each validated by the dataclass."""
    cfg = train_preset(preset, method).env
    return dataclasses.replace(cfg, num_envs=num_envs, seed=seed, **env)


class ClothFlingVectorEnv(VectorEnv):
    """``num_envs`` cloths as a Gymnasium ``VectorEnv`` (module docstring for the semantics)."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, num_envs: int, preset: str = "quick", method: str = "full", seed: int = 0, **env):
        self.cfg = env_config(num_envs, preset, method, seed, **env)
        self.env = FlingEnv(self.cfg)
        self.num_envs = num_envs
        n_obs = int(self.env.get_observations()["policy"].shape[1])
        box = gymnasium.spaces.Box
        self.single_observation_space = box(-np.inf, np.inf, (n_obs,), np.float32)
        self.single_action_space = box(-ACTION_BOUND, ACTION_BOUND, (NUM_ACTIONS,), np.float32)
        self.observation_space = gymnasium.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gymnasium.vector.utils.batch_space(self.single_action_space, num_envs)

    def _obs(self) -> np.ndarray:
        return self.env.get_observations()["policy"].detach().cpu().numpy().astype(np.float32)  # (E, 92)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """The start observation (E, 92); with ``seed``, new cloths drawn from that env seed."""
        super().reset(seed=seed)
        if seed is not None:
            self.cfg = dataclasses.replace(self.cfg, seed=int(seed))
            self.env = FlingEnv(self.cfg)
        return self._obs(), {}

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """One placement episode per env: obs (E, 92), rewards (E,), terminated, truncated, info."""
        start = self._obs()
        a = torch.as_tensor(np.asarray(actions, dtype=np.float32)).reshape(self.num_envs, NUM_ACTIONS)
        _, rewards, _, _ = self.env.step(a)
        info = episode_info(self.env)
        info["final_obs"] = start
        done = np.ones(self.num_envs, dtype=bool)
        return self._obs(), rewards.cpu().numpy(), done, ~done, info


def episode_info(env: FlingEnv) -> dict[str, np.ndarray]:
    """(E,) arrays of the last episode: height-aware coverage, fling flag, raw reward terms, safety."""
    r = env.last
    out = {"coverage": r.coverage_height_aware, "fling": r.fling, "safety": r.safety}
    out |= {f"r_{k}": v for k, v in r.terms.items()}
    return {k: v.detach().cpu().numpy() for k, v in out.items()}


def sb3_vec_env(num_envs: int, preset: str = "quick", method: str = "full", seed: int = 0, **env):
    """A Stable-Baselines3 ``VecEnv`` over the same env (needs ``pip install clothfling[sb3]``)."""
    from clothfling._sb3 import FlingVecEnv

    return FlingVecEnv(ClothFlingVectorEnv(num_envs, preset, method, seed, **env))


if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, vector_entry_point="clothfling.gym:ClothFlingVectorEnv")

__all__ = ["ACTION_BOUND", "ENV_ID", "ClothFlingVectorEnv", "env_config", "episode_info", "sb3_vec_env"]

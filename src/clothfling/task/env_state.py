"""Save and restore everything a ``FlingEnv`` carries from one step to the next (for exact resume).

One step is one whole episode that starts from the env's snapshot, so the env's state between steps is
small: the cloth lengths and materials, the start snapshot, the probing observation, the episode counter
and the generator that draws new lengths and materials (``probe_mode="resample"``). A checkpoint that
holds these, next to the policy, resumes a killed run bit for bit. Only the ``ClothBackend`` interface
(``sim.base``) is used, so every backend supports it.
"""

from __future__ import annotations

import torch

from clothfling.config import MATERIAL_FIELDS
from clothfling.sim.base import ClothState
from clothfling.sim.materials import EnvMaterials

__all__ = ["env_state", "load_env_state"]


def env_state(env) -> dict[str, torch.Tensor | int]:
    """A detached CPU copy of the env's between-step state (only tensors and ints: weights_only-safe)."""
    start: ClothState = env._start
    return {
        "lengths": env.lengths.detach().cpu().clone(),
        "materials": env.materials.table().clone(),  # (E, 5) MATERIAL_FIELDS order
        "obs": env._obs.detach().cpu().clone(),
        "start_positions": start.positions.detach().cpu().clone(),
        "start_velocities": start.velocities.detach().cpu().clone(),
        "start_grasped": start.grasped.detach().cpu().clone(),
        "start_grasp_w": start.grasp_w.detach().cpu().clone(),
        "generator": env._generator.get_state(),
        "episodes": int(env._episodes),
        "probe_diverged": int(env.probe_diverged),
    }


def _check_shapes(env, state: dict) -> None:
    """A state from another env size or cloth grid is refused with the tensor named (not a broadcast)."""
    want = {
        "lengths": tuple(env.lengths.shape),
        "obs": tuple(env._obs.shape),
        "start_positions": tuple(env._start.positions.shape),
        "start_velocities": tuple(env._start.velocities.shape),
    }
    for key, shape in want.items():
        got = tuple(state[key].shape)
        if got != shape:
            raise ValueError(f"env state {key} has shape {got}; this env needs {shape}")


def load_env_state(env, state: dict) -> None:
    """Put ``state`` (from ``env_state``) back into ``env``: new lengths or materials are rebuilt, the
    rest copied. A state saved before materials were per env has none: the env keeps its own."""
    _check_shapes(env, state)
    dev = env.device
    everyone = torch.ones(env.num_envs, dtype=torch.bool, device=dev)
    lengths = state["lengths"].to(torch.float64)
    table = state.get("materials", env.materials.table())  # (E, 5)
    mats = EnvMaterials(**{k: table[:, j].double() for j, k in enumerate(MATERIAL_FIELDS)})
    if not (
        torch.equal(lengths.cpu(), env.lengths.cpu()) and torch.equal(mats.table(), env.materials.table())
    ):
        env.lengths, env.materials = lengths.to(env.lengths.device), mats
        env.cloth.reshape(everyone, env.lengths, env._tcp0_w, mats)
    env._start = ClothState(
        positions=state["start_positions"].to(dev),
        velocities=state["start_velocities"].to(dev),
        grasped=state["start_grasped"].to(dev),
        grasp_w=state["start_grasp_w"].to(dev),
    )
    env._obs = state["obs"].to(dev)
    env._generator.set_state(state["generator"])
    env._episodes = int(state["episodes"])
    env.probe_diverged = int(state["probe_diverged"])
    env.cloth.restore(env._start, everyone)

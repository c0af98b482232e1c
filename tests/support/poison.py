"""A test hook that poisons cloth simulations mid-episode, to prove that divergence is survivable.

``PoisonedCloth`` wraps any ``ClothBackend`` and, before a frame, writes NaN positions or huge velocities
into randomly chosen envs through the backend's ``positions()`` / ``velocities()`` views (zero-copy
torch views, so the next frame integrates the corrupted state). Nothing else is touched: the backend's
own divergence guard must notice, ``FlingEnv`` must give the divergence penalty and reset the env, and
training must count it. It reaches training through ``clothfling.rl.train.train(env_hook=...)``; a test
hook, so it lives under tests/, not in the package.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

__all__ = ["PoisonedCloth", "poison", "poison_hook"]

KINDS = ("nan", "speed")
HUGE_SPEED = 1.0e4
"""[m/s] far past any ``sim.max_speed`` guard."""


def poison(cloth, envs: torch.Tensor, kind: str) -> None:
    """Corrupt envs ``envs`` (K,) int64 of ``cloth``: NaN positions or ``HUGE_SPEED`` velocities."""
    if kind not in KINDS:
        raise ValueError(f"kind = {kind!r} is not allowed; choose one of {', '.join(KINDS)}")
    view = cloth.positions() if kind == "nan" else cloth.velocities()  # (E, n_max, 3) zero-copy
    hit = torch.zeros(view.shape[:2], dtype=torch.bool, device=view.device)  # (E, n_max)
    hit[envs.to(view.device)] = True
    hit &= cloth.active_mask().to(view.device)  # real particles only: padding slots are never simulated
    if kind == "nan":
        view[hit] = float("nan")
    else:
        view[..., 2] = torch.where(hit, HUGE_SPEED, view[..., 2])


@dataclass
class PoisonedCloth:
    """A ``ClothBackend`` whose ``step`` poisons each env with probability ``rate`` per frame.

    Every other attribute is the wrapped backend's. ``log`` records (frame, env, kind) of each poisoning.
    """

    inner: object
    rate: float
    seed: int = 0
    only_envs: tuple[int, ...] | None = None
    """Restrict poisoning to these env ids (to test the report of an env that diverges repeatedly)."""
    log: list[tuple[int, int, str]] = field(default_factory=list)
    frame: int = 0

    def __post_init__(self) -> None:
        self._gen = torch.Generator().manual_seed(self.seed)

    def __getattr__(self, name: str):
        return getattr(self.inner, name)

    def step(self, grasp_w: torch.Tensor) -> None:
        """Poison, then step: the frame integrates the corrupted state and the backend's guard sees it."""
        hit = torch.rand(self.inner.num_envs, generator=self._gen) < self.rate
        if self.only_envs is not None:
            allowed = torch.zeros_like(hit)
            allowed[list(self.only_envs)] = True
            hit &= allowed
        envs = hit.nonzero().flatten()
        if len(envs):
            kind = KINDS[int(torch.randint(len(KINDS), (1,), generator=self._gen))]
            poison(self.inner, envs, kind)
            self.log += [(self.frame, int(e), kind) for e in envs]
        self.inner.step(grasp_w)
        self.frame += 1


def poison_hook(rate: float, seed: int = 0, only_envs: tuple[int, ...] | None = None):
    """An ``env_hook`` for ``train``: wraps the env's cloth in a ``PoisonedCloth`` and returns it."""

    def hook(env) -> PoisonedCloth:
        env.cloth = PoisonedCloth(env.cloth, rate, seed, only_envs)
        return env.cloth

    return hook

"""Black-box searches for the ``frontier`` section: one per (target, length), all asked and told at once.

``Cem``: the cross-entropy method of ``bench.difficulty`` (elite mean and std). ``Cma``: CMA-ES through
the ``cmaes`` library (one ``cmaes.CMA`` per search, maximising by telling it the negated score), the
stronger search issue 32 asks for beside it. Both draw from their own seeded generators, so a search
is a function of its seed; ``replay`` rebuilds one from saved generations for a resumed run.
"""

from __future__ import annotations

import numpy as np
import torch

from clothfling.bench.difficulty import cem_update

SEARCHES: tuple[str, ...] = ("cem", "cmaes")
ELITES = 4
"""Fewest elites a CEM update keeps (a quarter of the population where that is more)."""


class Cem:
    """S independent CEM searches over D dims, ``pop`` samples each per generation."""

    def __init__(self, s: int, d: int, pop: int, init_std: float, seed: int):
        self.mean = torch.zeros(s, d, dtype=torch.float64)  # (S, D)
        self.std = torch.full((s, d), init_std, dtype=torch.float64)
        self.pop, self.gen = pop, torch.Generator().manual_seed(seed)

    def ask(self) -> torch.Tensor:
        """(S, P, D) this generation's samples."""
        noise = torch.randn(*self.mean.shape[:1], self.pop, self.mean.shape[1], generator=self.gen)
        return self.mean.unsqueeze(1) + self.std.unsqueeze(1) * noise.double()

    def tell(self, samples: torch.Tensor, score: torch.Tensor) -> None:
        """Update every search from its samples (S, P, D) and their scores (S, P) (higher is better)."""
        for k in range(samples.shape[0]):
            self.mean[k], self.std[k] = cem_update(
                samples[k], score[k], min(max(ELITES, self.pop // 4), self.pop)
            )


class Cma:
    """S independent CMA-ES searches (``cmaes.CMA``, population ``pop``, step size ``init_std``)."""

    def __init__(self, s: int, d: int, pop: int, init_std: float, seed: int):
        from cmaes import CMA

        self.opts = [
            CMA(mean=np.zeros(d), sigma=init_std, population_size=pop, seed=seed * 10_007 + k)
            for k in range(s)
        ]
        self.pop = pop

    def ask(self) -> torch.Tensor:
        """(S, P, D) this generation's samples."""
        return torch.tensor(np.stack([[o.ask() for _ in range(self.pop)] for o in self.opts]))

    def tell(self, samples: torch.Tensor, score: torch.Tensor) -> None:
        """As ``Cem.tell``; CMA minimises, so it is told -score."""
        for k, o in enumerate(self.opts):
            o.tell([(samples[k, p].numpy(), -float(score[k, p])) for p in range(self.pop)])


def make_search(method: str, s: int, d: int, pop: int, init_std: float, seed: int) -> Cem | Cma:
    """A fresh ``method`` search ("cem" or "cmaes")."""
    return (Cma if method == "cmaes" else Cem)(s, d, pop, init_std, seed)


def replay(search: Cem | Cma, samples: list[torch.Tensor], scores: list[torch.Tensor]) -> None:
    """Bring a fresh search to where it was after the saved generations: each generation is asked again
    (the same draws, checked) and told its saved scores."""
    for g, (x, score) in enumerate(zip(samples, scores, strict=True)):
        again = search.ask()
        if not torch.allclose(again, x.to(again.dtype), rtol=0, atol=1e-12):
            raise ValueError(f"search state: generation {g} does not replay (another seed or method?)")
        search.tell(x.to(again.dtype), score)

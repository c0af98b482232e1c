"""``clothfling bench`` section ``difficulty``: the task's difficulty at the defaults.

Two cross-entropy searches over zero-weight DMP placements, in the policy's own action space (the raw
start, goal and tau entries of the 55-D action; the weights stay zero, so each sample is a scripted
motion), run through FlingEnv with the same number of episodes per length:

- ``fixed``: one placement for every cloth, scored by its mean height-aware coverage over the suite
  lengths;
- ``length_aware``: one search per suite length, scored on that length.

A fling bifurcates (``bench_fidelity``), so the best sample of a search is an optimistic pick. Every
search's winner is therefore re-scored on the same held-out lengths drawn from the training range.
The best fixed motion is the winner with the best held-out mean (a per-length winner may generalise
better than the fixed search's own); the length-aware choice uses the winner of the nearest suite
length. Those held-out means are the comparison.
"""

from __future__ import annotations

import dataclasses
import time

import torch

from clothfling.bench_scenes import SUITE_LENGTHS
from clothfling.config import DmpCfg, EnvCfg, SimCfg
from clothfling.motion.dmp import decode_action
from clothfling.task.env import NUM_ACTIONS, FlingEnv, uniform_lengths

SEARCHED = (0, 1, 2, 3, NUM_ACTIONS - 1)
"""Raw action entries searched: start x, z; goal x, z; tau (``dmp.decode_action``)."""
POPULATION = 24
ELITES = 6
GENERATIONS = 6
INIT_STD = 1.0
"""Initial std of the raw entries (the sigmoids map +-2 std to ~76 % of each range)."""
MIN_STD = 0.05
HELD_OUT = 12
"""Held-out lengths for re-scoring the winners."""


def cem_update(samples: torch.Tensor, scores: torch.Tensor, elites: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and std (D,) of the ``elites`` best of samples (P, D) by scores (P,), std floored at MIN_STD."""
    top = samples[scores.topk(elites).indices]  # (K, D)
    return top.mean(0), top.std(0).clamp_min(MIN_STD)


def _actions(raw: torch.Tensor) -> torch.Tensor:
    """(N, 55) zero-weight actions from the searched entries (N, 5)."""
    a = torch.zeros(raw.shape[0], NUM_ACTIONS, dtype=raw.dtype)
    a[:, list(SEARCHED)] = raw
    return a


def _placement(raw: torch.Tensor, dmp: DmpCfg) -> dict[str, float]:
    """Physical start, goal [m] and tau [s] of one searched vector (5,)."""
    p = decode_action(_actions(raw.unsqueeze(0)).double(), dmp)
    return {
        "start_x": float(p.y0[0, 0]),
        "start_z": float(p.y0[0, 1]),
        "goal_x": float(p.g[0, 0]),
        "goal_z": float(p.g[0, 1]),
        "tau": float(p.tau[0]),
    }


def _scores(env: FlingEnv, actions: torch.Tensor) -> torch.Tensor:
    """(E,) height-aware coverage of one placement episode per env."""
    env.step(actions.to(env.device))
    return env.last.coverage_height_aware.double().cpu()


def _search(env: FlingEnv, n_l: int, gen: torch.Generator, generations: int, pop: int) -> dict:
    """Both searches in one env: envs [fixed candidate p on length l] then [length l's candidate p].

    Env layout: the first pop * n_l envs hold fixed candidate p on length l at p * n_l + l, the next
    n_l * pop hold length l's candidate p at pop * n_l + l * pop + p.
    """
    d = len(SEARCHED)
    mean = torch.zeros(1 + n_l, d, dtype=torch.float64)  # (S, 5): search 0 fixed, 1 + l per length
    std = torch.full((1 + n_l, d), INIT_STD, dtype=torch.float64)
    best_score = torch.full((1 + n_l,), -1.0, dtype=torch.float64)
    best = torch.zeros(1 + n_l, d, dtype=torch.float64)
    history = []
    for _ in range(generations):
        samples = mean.unsqueeze(1) + std.unsqueeze(1) * torch.randn(1 + n_l, pop, d, generator=gen)
        raw = torch.cat((samples[0].repeat_interleave(n_l, 0), samples[1:].reshape(-1, d)))  # (E, 5)
        cov = _scores(env, _actions(raw).float())  # (E,)
        fixed = cov[: pop * n_l].reshape(1, pop, n_l).mean(-1)  # (1, P)
        scores = torch.cat((fixed, cov[pop * n_l :].reshape(n_l, pop)))  # (S, P)
        for s in range(1 + n_l):
            i = int(scores[s].argmax())
            if scores[s, i] > best_score[s]:
                best_score[s], best[s] = scores[s, i], samples[s, i]
            mean[s], std[s] = cem_update(samples[s], scores[s], min(ELITES, pop))
        history.append(best_score.tolist())
    return {"best": best, "best_score": best_score, "history": history}


def _held_out(cfg: EnvCfg, best: torch.Tensor, suite: torch.Tensor, n: int, gen: torch.Generator) -> dict:
    """Every search's winner (S, 5) re-scored on the same n fresh lengths -> coverage (S, H) and lengths."""
    lengths = uniform_lengths(cfg.cloth, n, gen)  # (H,)
    raw = best.repeat_interleave(n, 0)  # (S * H, 5): winner s on length h at s * H + h
    env = FlingEnv(dataclasses.replace(cfg, num_envs=len(raw)), lengths=lengths.repeat(len(best)))
    cov = _scores(env, _actions(raw).float()).reshape(len(best), n)  # (S, H)
    nearest = (lengths.unsqueeze(1) - suite.unsqueeze(0)).abs().argmin(1)  # (H,)
    return {
        "lengths": lengths.tolist(),
        "coverage": cov.tolist(),
        "length_aware": cov[1 + nearest, torch.arange(n)].tolist(),
    }


def difficulty_section(opts) -> dict:
    """Best fixed zero-weight placement vs the best per length, by CEM through FlingEnv (module doc)."""
    lengths_1 = SUITE_LENGTHS[1:2] if opts.quick else SUITE_LENGTHS
    generations, pop, n_held = (1, 2, 1) if opts.quick else (GENERATIONS, POPULATION, HELD_OUT)
    n_l = len(lengths_1)
    base = dataclasses.replace(EnvCfg(), sim=SimCfg(device=opts.device))
    suite = torch.tensor(lengths_1, dtype=torch.float64)
    env_lengths = torch.cat((suite.repeat(pop), suite.repeat_interleave(pop)))  # (2 pop L,)
    env = FlingEnv(dataclasses.replace(base, num_envs=len(env_lengths)), lengths=env_lengths)
    gen = torch.Generator().manual_seed(0)
    t = time.perf_counter()
    found = _search(env, n_l, gen, generations, pop)
    held = _held_out(base, found["best"], suite, n_held, gen)
    cov, aware = torch.tensor(held["coverage"]), torch.tensor(held["length_aware"])  # (S, H), (H,)
    pick = int(cov.mean(1).argmax())  # any winner may serve as the one fixed motion
    fixed = cov[pick]
    return {
        "lengths": list(lengths_1),
        "population": pop,
        "generations": generations,
        "episodes": generations * len(env_lengths) + (1 + n_l) * n_held,
        "wall_s": time.perf_counter() - t,
        "search_best": found["best_score"].tolist(),
        "search_history": found["history"],
        "best_fixed": _placement(found["best"][pick], base.dmp),
        "best_fixed_from": "fixed search" if pick == 0 else f"length {lengths_1[pick - 1]} search",
        "length_aware_best": [_placement(b, base.dmp) for b in found["best"][1:]],
        "held_out": held,
        "best_fixed_mean": float(fixed.mean()),
        "best_fixed_spread": float(fixed.max() - fixed.min()),
        "length_aware_mean": float(aware.mean()),
        "length_aware_spread": float(aware.max() - aware.min()),
    }

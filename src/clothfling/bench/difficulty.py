"""``clothfling bench`` section ``difficulty``: the task's difficulty at the defaults.

Two cross-entropy searches over DMP placements in the policy's own action space (the raw start, goal
and tau entries of the 55-D action; the RBF weights stay zero, or with ``difficulty_weight_blocks``
share one value per block of kernels so that the path can curve), run through FlingEnv with the same
number of episodes per length:

- ``fixed``: one placement for every cloth, scored by its mean objective over the suite lengths;
- ``length_aware``: one search per suite length, scored on that length.

The objective is height-aware coverage, or the paper's r_T (Eq. 16 with the safety penalty). They ask
different things: coverage is met by laying any length flat while pulling back, r_T's corner-x and
direction terms (weights 10 and 15) pay for landing the cloth far out, as the paper's policy learns.

A fling bifurcates (``bench_fidelity``), so the best sample of a search is an optimistic pick, and
every winner is re-scored on fresh rollouts:

- near the suite (``_near_suite``): each suite length moved by ``NEAR``, where the per-length winners
  were tuned; this compares the fixed motion with a length-aware one;
- held out (``_held_out``): lengths drawn from the training range. The best fixed motion is the
  winner with the best held-out mean of the objective (a per-length winner may generalise better than
  the fixed search's own). The nearest suite length's winner stands in for a length-aware motion
  there, which penalises it for the distance to that length; each winner on every length is also
  what one motion tuned on one length does to the others (the paper's single-length ablation).
"""

from __future__ import annotations

import dataclasses
import time

import torch

from clothfling.bench.scenes import SUITE_LENGTHS
from clothfling.config import DmpCfg, EnvCfg, SimCfg
from clothfling.motion.dmp import decode_action
from clothfling.task.env import NUM_ACTIONS, FlingEnv, uniform_lengths

SEARCHED = (0, 1, 2, 3, NUM_ACTIONS - 1)
"""Raw action entries searched directly: start x, z; goal x, z; tau (``dmp.decode_action``)."""
POPULATION = 24
ELITES = 6
GENERATIONS = 6
INIT_STD = 1.0
"""Initial std of the raw entries (the sigmoids map +-2 std to ~76 % of each range)."""
MIN_STD = 0.05
HELD_OUT = 12
"""Held-out lengths for re-scoring the winners."""
NEAR = (0.0025, 0.005, 0.0075, 0.01)
"""Steps [m] toward the middle of the length range by which each suite length is moved for the near-suite
re-score (``_near_suite``); inward, so that the range's ends stay inside it."""


def search_basis(groups: int, n_weights: int) -> torch.Tensor:
    """(D, 55) map from a searched vector (D = 5 + 2 groups) to a raw action: ``a = raw @ basis``.

    Rows 0-4 set ``SEARCHED``. With groups > 0 the rest set the raw RBF weights of the x and then the z
    axis in that many contiguous blocks of kernels, each block one shared value: straight start-to-goal
    lines (groups = 0) cannot curve, and a fling must.
    """
    basis = torch.zeros(len(SEARCHED) + 2 * groups, NUM_ACTIONS, dtype=torch.float64)
    basis[torch.arange(len(SEARCHED)), list(SEARCHED)] = 1.0
    blocks = torch.tensor_split(torch.arange(n_weights), groups) if groups else ()
    for b, kernels in enumerate(blocks):
        for axis in (0, 1):  # interleaved per kernel: w_1x, w_1z, w_2x, ...
            basis[len(SEARCHED) + 2 * b + axis, 4 + 2 * kernels + axis] = 1.0
    return basis


def cem_update(samples: torch.Tensor, scores: torch.Tensor, elites: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and std (D,) of the ``elites`` best of samples (P, D) by scores (P,), std floored at MIN_STD."""
    top = samples[scores.topk(elites).indices]  # (K, D)
    return top.mean(0), top.std(0).clamp_min(MIN_STD)


def _placement(raw: torch.Tensor, basis: torch.Tensor, dmp: DmpCfg) -> dict:
    """Physical start, goal [m], tau [s] and the raw weight blocks of one searched vector (D,)."""
    p = decode_action((raw @ basis).unsqueeze(0), dmp)
    return {
        "start_x": float(p.y0[0, 0]),
        "start_z": float(p.y0[0, 1]),
        "goal_x": float(p.g[0, 0]),
        "goal_z": float(p.g[0, 1]),
        "tau": float(p.tau[0]),
        "weight_blocks_raw": raw[len(SEARCHED) :].tolist(),
    }


OBJECTIVES = ("coverage", "reward")
"""Columns of ``_scores``: height-aware coverage, r_T."""


def _scores(env: FlingEnv, actions: torch.Tensor) -> torch.Tensor:
    """(E, 2) height-aware coverage and r_T of one placement episode per env (``OBJECTIVES``)."""
    env.step(actions.to(env.device))
    r = env.last
    return torch.stack((r.coverage_height_aware, r.total), dim=1).double().cpu()


def _search(
    env: FlingEnv, basis: torch.Tensor, n_l: int, gen: torch.Generator, generations: int, pop: int, col: int
) -> dict:
    """Both searches in one env, maximising ``_scores`` column col: envs [fixed candidate p on length l]
    then [length l's candidate p].

    Env layout: the first pop * n_l envs hold fixed candidate p on length l at p * n_l + l, the next
    n_l * pop hold length l's candidate p at pop * n_l + l * pop + p.
    """
    d = len(basis)
    mean = torch.zeros(1 + n_l, d, dtype=torch.float64)  # (S, D): search 0 fixed, 1 + l per length
    std = torch.full((1 + n_l, d), INIT_STD, dtype=torch.float64)
    best_score = torch.full((1 + n_l,), -torch.inf, dtype=torch.float64)
    best = torch.zeros(1 + n_l, d, dtype=torch.float64)
    history = []
    for _ in range(generations):
        samples = mean.unsqueeze(1) + std.unsqueeze(1) * torch.randn(1 + n_l, pop, d, generator=gen)
        raw = torch.cat((samples[0].repeat_interleave(n_l, 0), samples[1:].reshape(-1, d)))  # (E, D)
        score = _scores(env, (raw @ basis).float())[:, col]  # (E,)
        fixed = score[: pop * n_l].reshape(1, pop, n_l).mean(-1)  # (1, P)
        scores = torch.cat((fixed, score[pop * n_l :].reshape(n_l, pop)))  # (S, P)
        for s in range(1 + n_l):
            i = int(scores[s].argmax())
            if scores[s, i] > best_score[s]:
                best_score[s], best[s] = scores[s, i], samples[s, i]
            mean[s], std[s] = cem_update(samples[s], scores[s], min(ELITES, pop))
        history.append(best_score.tolist())
    return {"best": best, "best_score": best_score, "history": history}


def _rescore(cfg: EnvCfg, best: torch.Tensor, basis: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
    """Every search's winner (S, D) on every length (H,) in one FlingEnv -> coverage and r_T (S, H, 2)."""
    raw = best.repeat_interleave(len(lengths), 0)  # (S * H, D): winner s on length h at s * H + h
    env = FlingEnv(dataclasses.replace(cfg, num_envs=len(raw)), lengths=lengths.repeat(len(best)))
    return _scores(env, (raw @ basis).float()).reshape(len(best), len(lengths), 2)


def _held_out(sc: torch.Tensor, lengths: torch.Tensor, suite: torch.Tensor) -> dict:
    """Winners' scores (S, H, 2) on fresh lengths (H,); ``length_aware*`` (H,) take, at each length,
    the winner of the nearest suite length."""
    nearest = 1 + (lengths.unsqueeze(1) - suite.unsqueeze(0)).abs().argmin(1)  # (H,) winner index
    aware = sc[nearest, torch.arange(len(lengths))]  # (H, 2)
    return {
        "lengths": lengths.tolist(),
        "coverage": sc[..., 0].tolist(),
        "reward": sc[..., 1].tolist(),
        "length_aware": aware[:, 0].tolist(),
        "length_aware_reward": aware[:, 1].tolist(),
    }


def near_lengths(suite: torch.Tensor, length_range: tuple[float, float]) -> torch.Tensor:
    """(L * J,) [m] each suite length (L,) moved by every ``NEAR`` step toward the range's middle."""
    mid = 0.5 * (length_range[0] + length_range[1])
    sign = torch.where(suite < mid, 1.0, -1.0).to(suite.dtype)  # (L,)
    return (suite.unsqueeze(1) + sign.unsqueeze(1) * torch.tensor(NEAR, dtype=suite.dtype)).flatten()


def _near_suite(sc: torch.Tensor, lengths: torch.Tensor, pick: int) -> dict:
    """Winners' scores (S, L, J, 2) on the suite lengths moved by ``NEAR`` (L * J,): the fixed motion
    (winner pick) against each length's own winner, where each was tuned (fresh rollouts: a fling
    bifurcates)."""
    n_l = sc.shape[1]
    own = sc[1 + torch.arange(n_l), torch.arange(n_l)]  # (L, J, 2)
    return {
        "offsets": list(NEAR),
        "lengths": lengths.reshape(n_l, -1).tolist(),
        "coverage": sc[..., 0].tolist(),
        "reward": sc[..., 1].tolist(),
        "fixed_coverage": float(sc[pick, ..., 0].mean()),
        "fixed_reward": float(sc[pick, ..., 1].mean()),
        "fixed_coverage_per_length": sc[pick, ..., 0].mean(-1).tolist(),
        "fixed_reward_per_length": sc[pick, ..., 1].mean(-1).tolist(),
        "length_aware_coverage": float(own[..., 0].mean()),
        "length_aware_reward": float(own[..., 1].mean()),
        "length_aware_coverage_per_length": own[..., 0].mean(-1).tolist(),
        "length_aware_reward_per_length": own[..., 1].mean(-1).tolist(),
    }


def difficulty_section(opts) -> dict:
    """Best fixed placement vs the best per length, by CEM through FlingEnv (module doc)."""
    lengths_1 = SUITE_LENGTHS[1:2] if opts.quick else SUITE_LENGTHS
    generations, pop, n_held = (1, 2, 1) if opts.quick else (GENERATIONS, POPULATION, HELD_OUT)
    n_l = len(lengths_1)
    base = dataclasses.replace(EnvCfg(), sim=SimCfg(device=opts.device))
    suite = torch.tensor(lengths_1, dtype=torch.float64)
    env_lengths = torch.cat((suite.repeat(pop), suite.repeat_interleave(pop)))  # (2 pop L,)
    env = FlingEnv(dataclasses.replace(base, num_envs=len(env_lengths)), lengths=env_lengths)
    gen = torch.Generator().manual_seed(0)
    t = time.perf_counter()
    col = OBJECTIVES.index(opts.difficulty_objective)
    basis = search_basis(opts.difficulty_weight_blocks, base.dmp.n_weights)  # (D, 55)
    found = _search(env, basis, n_l, gen, generations, pop, col)
    fresh = uniform_lengths(base.cloth, n_held, gen)  # (H,)
    near = near_lengths(suite, (base.cloth.length_min, base.cloth.length_max))  # (L * J,)
    sc = _rescore(base, found["best"], basis, torch.cat((fresh, near)))  # (S, H + L J, 2)
    held = _held_out(sc[:, :n_held], fresh, suite)
    cov, rew = sc[:, :n_held, 0], sc[:, :n_held, 1]  # (S, H) each
    pick = int((cov, rew)[col].mean(1).argmax())  # any winner may serve as the one fixed motion
    fixed = cov[pick]
    aware = torch.tensor(held["length_aware"])  # (H,)
    return {
        "objective": opts.difficulty_objective,
        "weight_blocks": opts.difficulty_weight_blocks,
        "lengths": list(lengths_1),
        "population": pop,
        "generations": generations,
        "episodes": generations * len(env_lengths) + (1 + n_l) * (n_held + len(near)),
        "wall_s": time.perf_counter() - t,
        "search_best": found["best_score"].tolist(),
        "search_history": found["history"],
        "best_fixed": _placement(found["best"][pick], basis, base.dmp),
        "best_fixed_from": "fixed search" if pick == 0 else f"length {lengths_1[pick - 1]} search",
        "length_aware_best": [_placement(b, basis, base.dmp) for b in found["best"][1:]],
        "held_out": held,
        "best_fixed_mean": float(fixed.mean()),
        "best_fixed_spread": float(fixed.max() - fixed.min()),
        "best_fixed_reward_mean": float(rew[pick].mean()),
        "length_aware_mean": float(aware.mean()),
        "length_aware_spread": float(aware.max() - aware.min()),
        "length_aware_reward_mean": float(torch.tensor(held["length_aware_reward"]).mean()),
        "near_suite": _near_suite(sc[:, n_held:].reshape(1 + n_l, n_l, len(NEAR), 2), near, pick),
    }

"""Several training seeds per method: pooled summaries, spreads over seeds, paired method differences.

A single run's mean ± std over cloths says how one policy varies from cloth to cloth, not how far the
method's mean would move with another training run; PPO runs differ by seed far more than the s.e.
over 500 cloths suggests. So each method is summarised twice: over every cloth of every seed (pooled;
the eval JSON schema, so the tables read it as they read one eval) and over the per-seed means (their
standard error). Methods are compared on differences of means: paired by training seed, and per cloth
on the first common seed, which is exact because every method is evaluated on the same cloths.

Spreads over cloths use the population std (as ``summarise``); standard errors use the sample std
(n - 1) of what is averaged, divided by sqrt(n), and are ``None`` for n < 2 (shown as "n/a").
"""

from __future__ import annotations

import math

from clothfling.config import ConfigError
from clothfling.eval.evaluate import summarise
from clothfling.task.rewards import TERMS

COMPARED = {"r_T": "total", "coverage": "coverage_height_aware", "corner_x": "corner_x_raw"}
"""Comparison metric -> per-cloth key: total reward, height-aware coverage [1], raw corner-x [m]."""
LENGTH_TOL = 1e-9
"""[m] Two evals hold the same cloths when their per-cloth lengths agree to this (they are one draw)."""


def spread(values: list[float]) -> dict:
    """Mean, sample std and standard error of ``values``; std and se are None with fewer than 2."""
    n = len(values)
    mean = sum(values) / n
    if n < 2:
        return {"n": n, "mean": mean, "std": None, "se": None}
    std = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    return {"n": n, "mean": mean, "std": std, "se": std / math.sqrt(n)}


def seed_means(summary: dict) -> dict[str, float]:
    """The means of one eval summary that the tables give a standard error over seeds."""
    means = {
        f"{k}_{kind}": summary["rewards"][k][kind]["mean"] for k in TERMS for kind in ("raw", "weighted")
    }
    means["total"] = summary["rewards"]["total"]["raw"]["mean"]
    for view in ("height_aware", "projected"):
        cov = summary["coverage"][view]
        means[f"coverage_{view}"] = cov["mean"]
        means[f"above_80_{view}"] = cov["frac_above_80"]
    return means


def _lengths(result: dict) -> list[float]:
    return [r["length"] for r in result["per_cloth"]]


def _same_cloths(a: dict, b: dict, what: str) -> None:
    """A ConfigError unless ``a`` and ``b`` were evaluated on the same cloths in the same order."""
    la, lb = _lengths(a), _lengths(b)
    same = a["seed"] == b["seed"] and len(la) == len(lb)
    if not same or any(abs(x - y) > LENGTH_TOL for x, y in zip(la, lb, strict=True)):
        raise ConfigError(
            f"{what} were not evaluated on the same cloths ({len(la)} cloths of eval seed {a['seed']} "
            f"vs {len(lb)} of eval seed {b['seed']}); evaluate all with the same --cloths and --seed"
        )


def pool(evals: dict[int, dict]) -> dict:
    """One method's eval JSONs keyed by training seed -> its results.json entry (no per-cloth rows).

    The entry has the eval JSON schema with every seed's cloths pooled (``n_cloths`` stays the cloths
    per seed; ``n_episodes`` counts all), plus ``train_seeds``, ``checkpoints``, ``over_seeds``
    (``spread`` of each ``seed_means`` key) and ``per_seed`` (each seed's own summary).
    """
    seeds = sorted(evals)
    first = evals[seeds[0]]
    for s in seeds[1:]:
        _same_cloths(first, evals[s], f"{first['method']} seeds {seeds[0]} and {s}")
    rows = [row for s in seeds for row in evals[s]["per_cloth"]]
    pooled = summarise(
        rows,
        method=first["method"],
        checkpoint=None,
        seed=first["seed"],
        limits=first["limits"],
        physics=first.get("physics"),
    )
    del pooled["per_cloth"], pooled["checkpoint"]
    per_seed = {s: {k: v for k, v in evals[s].items() if k != "per_cloth"} for s in seeds}
    means = [seed_means(per_seed[s]) for s in seeds]
    return pooled | {
        "n_cloths": first["n_cloths"],
        "n_episodes": len(rows),
        "train_seeds": seeds,
        "checkpoints": {str(s): evals[s]["checkpoint"] for s in seeds},
        "over_seeds": {k: spread([m[k] for m in means]) for k in means[0]},
        "per_seed": {str(s): v for s, v in per_seed.items()},
    }


def _mean(result: dict, key: str) -> float:
    return sum(r[key] for r in result["per_cloth"]) / len(result["per_cloth"])


def difference(a: dict[int, dict], b: dict[int, dict], metric: str) -> dict:
    """Mean ``metric`` of method a minus method b (eval JSONs keyed by training seed).

    ``over_seeds``: ``spread`` of the per-seed differences on the seeds both have (paired by seed);
    ``per_cloth``: ``spread`` of the per-cloth differences on the first common seed, which removes the
    cloth-to-cloth variance both methods share but not the seed-to-seed one.
    """
    seeds = sorted(set(a) & set(b))
    if not seeds:
        raise ConfigError(f"no common training seed to compare (seeds {sorted(a)} vs {sorted(b)})")
    key = COMPARED[metric]
    for s in seeds:
        _same_cloths(a[s], b[s], f"{a[s]['method']} and {b[s]['method']} (seed {s})")
    rows = zip(a[seeds[0]]["per_cloth"], b[seeds[0]]["per_cloth"], strict=True)
    return {
        "seeds": seeds,
        "over_seeds": spread([_mean(a[s], key) - _mean(b[s], key) for s in seeds]),
        "per_cloth": {"seed": seeds[0], **spread([x[key] - y[key] for x, y in rows])},
    }


def comparisons(evals: dict[str, dict[int, dict]], base: str = "full") -> dict[str, dict]:
    """``base`` minus each other evaluated method, for every ``COMPARED`` metric; {} without ``base``."""
    if base not in evals:
        return {}
    return {
        other: {metric: difference(evals[base], evals[other], metric) for metric in COMPARED}
        for other in evals
        if other != base
    }

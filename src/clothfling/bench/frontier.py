"""``clothfling bench`` section ``frontier``: the best coverage reachable at each corner-x, within the arms.

What the task allows in our physics (issue 15 item 1), measured rather than assumed. For each suite
length and each corner-x target x* in ``TARGETS``, a cross-entropy search through FlingEnv (arms, IK,
the env's Panda limits in the loop, the default ``env.limits``) maximises

    coverage - SHORTFALL * max(0, x* - corner_x) - [safety violated]

over DMP placements: the policy's raw start, goal and tau, with the RBF weights in ``weight_blocks``
blocks per axis (``difficulty.search_basis``: the path can curve, as a fling's must). One more search
per length aims at the dynamic fling instead: it climbs the fling margin (``task.episode.fling_measures``)
to the flag, then maximises coverage + ``FLING_BONUS`` among flagged episodes (``_objective``).
Samples that would need more than ``MAX_TIME_SCALE`` x their commanded time to fit the limits are
rejected unrun (they count as unsafe). Every episode of every search is kept, with its fling flag,
fling margin and peak TCP speed. The env is the ``frontier_preset``'s (default ``fling``: the DMP box
the shipped policies use). The frontier at x is the best height-aware coverage of any safe, undiverged
episode whose raw corner-x (Eq. 14, metres from the robot base) is >= x: an upper envelope, so it can
only fall as x grows.

A fling bifurcates (``bench.fidelity``), so the search envelope is optimistic: each episode that
makes the envelope is re-run on fresh cloths ``difficulty.NEAR`` from its length, and the
``rescored`` frontier uses the means of those re-runs. Both are reported, with the winners' actions.
The searches start from the zero action and know nothing the policy does not; with
``bench.frontier_init`` they start at a trained policy's action on each length instead (in that run's
env, at PPO's initial std), so the frontier can only add to what the policy found.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import torch

from clothfling.atomic import atomic_torch_save
from clothfling.bench.difficulty import NEAR, near_lengths, search_basis
from clothfling.bench.scenes import SUITE_LENGTHS
from clothfling.bench.search import make_search, replay
from clothfling.config import ConfigError, EnvCfg
from clothfling.presets import env_preset
from clothfling.task.env import FlingEnv

TARGETS = (0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
"""Corner-x targets x* [m] of the searches, one search per target and length."""
BINS = tuple(round(0.3 + 0.05 * k, 2) for k in range(15))
"""Corner-x values [m] at which the frontier is reported (0.3 .. 1.0)."""
SHORTFALL = 5.0
"""Coverage lost per metre that an episode's corner-x falls short of its search's target."""
INIT_STD = 1.5
"""Initial std of the searched raw entries: wide enough that weights reach the 100 tanh map's range."""
INIT_STD_AROUND_POLICY = 0.5
"""Initial std around a trained policy's action (``bench.frontier_init``): PPO's own initial std."""
WEIGHT_BLOCKS = 4
"""RBF weight blocks per axis in the searched vector (D = 5 + 2 blocks)."""
FLING_BONUS = 1.0
"""Score of the fling flag in the fling-aimed search: a flagged episode beats any unflagged one."""
MAX_TIME_SCALE = 3.0
"""The searches' ``env.max_time_scale``: a sample that would run > 3x its commanded time is rejected
(unusable), not run. At std 1.5 on the fling box ~1-2 % of samples need more (one of 432 needed 84x, a
251 s placement that held the other 431: ~43 min per generation); a motion that slow is no fling."""
EPISODE_KEYS = ("coverage", "corner_x", "usable", "fling", "peak_tcp_speed", "fling_margin")
"""Columns of an episode row."""


def policy_offset(env: FlingEnv, run: Path | None) -> torch.Tensor:
    """(E, 55) raw action the searches add their samples to: zero, or run's deterministic policy on each
    env's own observation (probe included)."""
    if run is None:
        return torch.zeros(env.num_envs, env.num_actions)
    from clothfling.eval.evaluate import load_policy
    from clothfling.rl.checkpoint import load_config, resolve_checkpoint

    run_dir, checkpoint = resolve_checkpoint(run)
    with torch.inference_mode():
        return load_policy(env, load_config(run_dir), checkpoint)(env.get_observations()).float().cpu()


def _env_cfg(opts) -> EnvCfg:
    """The searches' env: the init run's env or ``frontier_preset``'s, on ``opts.device``, with the cap."""
    if opts.frontier_init is not None:
        from clothfling.rl.checkpoint import load_config, resolve_checkpoint

        preset = load_config(resolve_checkpoint(opts.frontier_init)[0]).env
    else:
        preset = env_preset(opts.frontier_preset)
    sim = dataclasses.replace(preset.sim, device=opts.device)
    cloth = dataclasses.replace(preset.cloth, air=opts.frontier_air or preset.cloth.air)
    limits = opts.frontier_limits or preset.limits
    return dataclasses.replace(
        preset, sim=sim, cloth=cloth, limits=limits, max_time_scale=MAX_TIME_SCALE, probe_mode="once"
    )


def _episodes(env: FlingEnv, actions: torch.Tensor) -> torch.Tensor:
    """(E, 6) one episode per env: the ``EPISODE_KEYS`` (usable = safe and not diverged, fling: 1/0)."""
    env.step(actions.to(env.device))
    r = env.last
    usable = ~(r.safety | r.diverged)
    margin = r.fling_margin.clamp_min(-1.0)  # [m] -inf (no airborne frame) as a finite worst
    cols = (
        r.coverage_height_aware,
        r.terms["corner_x"],
        usable.float(),
        r.fling.float(),
        r.peak_tcp_speed,
        margin,
    )
    return torch.stack(cols, 1).double().cpu()


def _objective(ep: torch.Tensor, target: torch.Tensor, bonus: torch.Tensor) -> torch.Tensor:
    """(E,) search score of episodes ep (E, 6) against per-env corner-x targets (E,) [m] and fling
    bonuses (E,). Where the bonus is set (the fling search), an unflagged episode scores its fling
    margin plus its coverage (< 1 + the bonus), a flagged one bonus + coverage: the search climbs
    towards the flag first, then the best flagged coverage."""
    shortfall = (target - ep[:, 1]).clamp_min(0.0)
    score = ep[:, 0] - SHORTFALL * shortfall - (1.0 - ep[:, 2])
    toward = torch.where(ep[:, 3] > 0, bonus, ep[:, 5].clamp_max(0.0))  # (E,)
    return score + torch.where(bonus > 0, toward, torch.zeros_like(score))


def envelope(cov: torch.Tensor, cx: torch.Tensor, usable: torch.Tensor, bins: torch.Tensor) -> tuple:
    """Best coverage (B,) and the index of its episode (B,) (-1: none) among usable episodes with
    corner-x >= each bin (B,); cov, cx, usable (N,). Coverage is -inf where no episode reaches a bin."""
    ok = usable.bool().unsqueeze(0) & (cx.unsqueeze(0) >= bins.unsqueeze(1))  # (B, N)
    masked = torch.where(ok, cov.unsqueeze(0), torch.tensor(-torch.inf, dtype=cov.dtype))
    best, idx = masked.max(1)
    return best, torch.where(torch.isfinite(best), idx, -1)


def _search(
    env: FlingEnv,
    basis: torch.Tensor,
    n_l: int,
    generations: int,
    pop: int,
    targets: torch.Tensor,
    bonuses: torch.Tensor,
    offset: torch.Tensor,
    init_std: float,
    method: str = "cem",
    seed: int = 0,
    state: Path | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """All searches at once: env (t, l, p) at (t * n_l + l) * pop + p, search t aiming at corner-x
    targets[t] with fling bonus bonuses[t]; env e runs offset[e] (E, 55) + its sample @ basis. ``method``
    is ``bench.search``'s cem or cmaes, drawn from ``seed``. Returns every sample (G, S, P, D) and its
    episode (G, S, P, 6), S = targets x lengths. With ``state``, every finished generation is saved
    there (atomically) and a re-run continues from the last one (the search replayed to it)."""
    d, s, k_ep = len(basis), len(targets) * n_l, len(EPISODE_KEYS)
    target_env = targets.repeat_interleave(n_l * pop)  # (S * P,)
    bonus_env = bonuses.repeat_interleave(n_l * pop)  # (S * P,)
    search = make_search(method, s, d, pop, init_std, seed)
    samples_all, episodes_all = [], []
    key = {"targets": targets.tolist(), "bonuses": bonuses.tolist(), "n_l": n_l, "pop": pop, "d": d}
    key |= {"max_time_scale": env.cfg.max_time_scale, "offset": offset.tolist(), "init_std": init_std}
    key |= {"method": method, "seed": seed, "air": env.cfg.cloth.air, "limits": env.cfg.limits}

    def scores(ep: torch.Tensor) -> torch.Tensor:  # (S, P) of episodes (S * P, 6)
        return _objective(ep, target_env, bonus_env).reshape(s, pop)

    if state is not None and state.is_file():
        samples_all, episodes_all = _resume(state, key)
        replay(search, samples_all, [scores(e.reshape(-1, k_ep)) for e in episodes_all])
    for _ in range(len(samples_all), generations):
        samples = search.ask()  # (S, P, D)
        ep = _episodes(env, offset + (samples.reshape(-1, d) @ basis).float())  # (S * P, 6)
        search.tell(samples, scores(ep))
        samples_all.append(samples)
        episodes_all.append(ep.reshape(s, pop, k_ep))
        if state is not None:
            atomic_torch_save(state, {"key": key, "samples": samples_all, "episodes": episodes_all})
    return torch.stack(samples_all), torch.stack(episodes_all)


def _resume(state: Path, key: dict) -> tuple[list, list]:
    """The samples and episodes of the generations saved in ``state`` by the same search."""
    saved = torch.load(state, weights_only=True)
    if saved.get("key") != key:
        raise ConfigError(
            f"bench.frontier_state = {state} was saved by another search ({saved.get('key')}); move it away"
        )
    return list(saved["samples"]), list(saved["episodes"])


def _by_length(x: torch.Tensor, n_l: int) -> list[torch.Tensor]:
    """Per length, every (generation, target, member) row of x (G, T * L, P, K) -> L tensors (G T P, K)."""
    g, s, p, k = x.shape
    per = x.reshape(g, s // n_l, n_l, p, k).transpose(0, 2)  # (L, T, G, P, K)
    return [per[i].reshape(-1, k) for i in range(n_l)]


def _rescore(cfg: EnvCfg, actions: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
    """Mean (W, 6) episode row (``EPISODE_KEYS``; usable and fling as fractions) of winners' actions
    (W, 55) over their near lengths (W, J), each winner on its own J fresh cloths."""
    w, j = lengths.shape
    env = FlingEnv(dataclasses.replace(cfg, num_envs=w * j), lengths=lengths.reshape(-1))
    ep = _episodes(env, actions.repeat_interleave(j, 0))  # (W * J, 6)
    return ep.reshape(w, j, -1).mean(1)


def pareto(cov: torch.Tensor, cx: torch.Tensor, usable: torch.Tensor) -> list[int]:
    """Indices of the usable episodes that no other usable one beats on both coverage and corner-x
    (cov, cx, usable (N,)), by rising corner-x: the exact envelope that ``envelope`` samples at bins."""
    order = [int(i) for i in torch.argsort(cx, descending=True, stable=True) if usable[i] > 0]
    front, best = [], -torch.inf
    for i in order:  # farthest first: keep each one that covers more than every farther one
        if cov[i] > best:
            front.append(i)
            best = cov[i]
    return front[::-1]


def _listed(best: torch.Tensor, idx: torch.Tensor) -> list[float | None]:
    """An ``envelope``'s best coverages (B,) as JSON: None where no episode reached the bin (idx -1)."""
    return [None if i < 0 else float(b) for b, i in zip(best, idx, strict=True)]


def _length_frontier(cfg: EnvCfg, basis, offset, length, samples, episodes, bins, init: bool) -> dict:
    """The search envelope and its re-scored version for one length; samples (N, D), episodes (N, 6),
    offset (55,) the raw action the samples are added to (with ``init``, a policy's: it is re-scored
    too, as ``policy``)."""
    cov, cx, usable, fling, peak, margin = episodes.unbind(1)
    best, idx = envelope(cov, cx, usable, bins)
    fl_best, fl_idx = envelope(cov, cx, usable * fling, bins)
    front = pareto(cov, cx, usable)
    winners = sorted({int(i) for i in torch.cat((idx, fl_idx)) if i >= 0} | set(front))
    out = {"length": length, "search": _listed(best, idx)}
    out["pareto"] = [[float(cx[i]), float(cov[i])] for i in front]
    out["points"] = [  # every usable episode: corner-x [m], coverage, fling flag (for the plot)
        [round(float(cx[i]), 4), round(float(cov[i]), 4), int(fling[i])]
        for i in range(len(cx))
        if usable[i] > 0
    ]
    out["search_corner_x"] = [None if i < 0 else float(cx[i]) for i in idx]
    out["fling_search"] = _listed(fl_best, fl_idx)
    ok = usable.bool()
    out["usable_episodes"] = int(ok.sum())
    out["fling_episodes"] = int((ok & fling.bool()).sum())
    out["peak_tcp_speed_max"] = float(peak[ok].max()) if ok.any() else None
    out["fling_margin_max"] = float(margin[ok].max()) if ok.any() else None
    out["rescored"] = [None] * len(bins)
    out["fling_rescored"] = [None] * len(bins)
    out["rescored_pareto"], out["winners"] = [], []
    if not winners:
        return out
    near = near_lengths(
        torch.tensor([length], dtype=torch.float64), (cfg.cloth.length_min, cfg.cloth.length_max)
    )
    actions = offset + (samples[winners] @ basis).float()  # (W, 55)
    if init:
        actions = torch.cat((actions, offset.unsqueeze(0)))  # the policy's own action, last
    fresh = _rescore(cfg, actions, near.expand(len(actions), -1))  # (W (+1), 6)
    if init:
        out["policy"], fresh = fresh[-1].tolist(), fresh[:-1]
    re_ok = fresh[:, 2] >= 1.0
    re_best, re_idx = envelope(fresh[:, 0], fresh[:, 1], re_ok, bins)
    out["rescored"] = _listed(re_best, re_idx)
    re_front = pareto(fresh[:, 0], fresh[:, 1], re_ok.double())
    out["rescored_pareto"] = [[float(fresh[i, 1]), float(fresh[i, 0])] for i in re_front]
    re_fl, re_fl_idx = envelope(fresh[:, 0], fresh[:, 1], (fresh[:, 2] >= 1.0) & (fresh[:, 3] >= 1.0), bins)
    out["fling_rescored"] = _listed(re_fl, re_fl_idx)
    out["winners"] = [
        {"raw": samples[w].tolist(), "search": episodes[w].tolist(), "rescored": fresh[k].tolist()}
        for k, w in enumerate(winners)
    ]
    return out


def frontier_section(opts) -> dict:
    """Coverage against corner-x per suite length, by CEM through FlingEnv within the limits (module doc)."""
    lengths = SUITE_LENGTHS[1:2] if opts.quick else SUITE_LENGTHS
    corner_targets = opts.frontier_targets
    if corner_targets is None:
        corner_targets = TARGETS[::4] if opts.quick else TARGETS
    fling_targets = opts.frontier_fling_targets
    targets = torch.tensor((*corner_targets, *fling_targets), dtype=torch.float64)  # fling searches last
    bonuses = torch.zeros_like(targets)
    # every flagged episode outscores every unflagged one of its search, whatever its shortfall
    bonuses[len(corner_targets) :] = FLING_BONUS + SHORTFALL * targets[len(corner_targets) :]
    generations, pop = (1, 2) if opts.quick else (opts.frontier_generations, opts.frontier_population)
    blocks = opts.frontier_weight_blocks
    cfg = _env_cfg(opts)
    n_l = len(lengths)
    env_lengths = torch.tensor(lengths, dtype=torch.float64).repeat_interleave(pop).repeat(len(targets))
    env = FlingEnv(dataclasses.replace(cfg, num_envs=len(env_lengths)), lengths=env_lengths)
    basis = search_basis(blocks, cfg.dmp.n_weights)  # (D, 55)
    t0 = time.perf_counter()
    offset = policy_offset(env, opts.frontier_init)  # (E, 55)
    init_std = INIT_STD if opts.frontier_init is None else INIT_STD_AROUND_POLICY
    samples, episodes = _search(
        env,
        basis,
        n_l,
        generations,
        pop,
        targets,
        bonuses,
        offset,
        init_std,
        opts.frontier_search,
        opts.frontier_seed,
        opts.frontier_state,
    )
    bins = torch.tensor(BINS, dtype=torch.float64)
    per_sample, per_episode = _by_length(samples, n_l), _by_length(episodes, n_l)
    per_length = [
        _length_frontier(
            cfg,
            basis,
            offset[k * pop],
            length,
            per_sample[k],
            per_episode[k],
            bins,
            opts.frontier_init is not None,
        )
        for k, length in enumerate(lengths)
    ]
    return {
        "bins": list(BINS),
        "preset": opts.frontier_preset if opts.frontier_init is None else None,
        "init": None if opts.frontier_init is None else str(opts.frontier_init),
        "init_std": init_std,
        "dmp_x_range": list(cfg.dmp.x_range),
        "episode_keys": list(EPISODE_KEYS),
        "targets": list(corner_targets),
        "fling_targets": list(fling_targets),
        "fling_bonus": FLING_BONUS,
        "weight_blocks": blocks,
        "population": pop,
        "generations": generations,
        "limits": cfg.limits,
        "physics": {"air": cfg.cloth.air, "limits": cfg.limits, "robot": cfg.robot.model},
        "search": opts.frontier_search,
        "search_seed": opts.frontier_seed,
        "max_time_scale": cfg.max_time_scale,
        "episodes": samples[..., 0].numel()
        + sum(len(NEAR) * (len(p["winners"]) + ("policy" in p)) for p in per_length),
        "wall_s": time.perf_counter() - t0,
        "lengths": per_length,
    }


def _step(front: list[list[float]]) -> tuple[list[float], list[float]]:
    """A Pareto front [[corner-x, coverage], ...] by rising corner-x as the envelope's step line: the
    best coverage at corner-x >= x, from the front's first point to its last."""
    xs, ys = [front[0][0]], [front[0][1]]
    for (x0, _), (_, y1) in zip(front, front[1:], strict=False):
        xs += [x0, x0]
        ys += [ys[-1], y1]
    xs.append(front[-1][0])
    ys.append(front[-1][1])
    return xs, ys


def plot_frontier(result: dict, path: Path) -> Path:
    """Coverage against corner-x per length: every usable episode (dots; flung ones ringed), the search's
    exact envelope (line), the re-scored one (dashed) and, for a policy-started search, the policy's own
    re-scored action (star)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for k, per in enumerate(result["lengths"]):
        colour, name = f"C{k}", f"L = {per['length']:.3f} m"
        pts = per.get("points", [])
        if pts:
            ax.scatter([p[0] for p in pts], [100 * p[1] for p in pts], s=4, color=colour, alpha=0.25, lw=0)
            flung = [p for p in pts if p[2]]
            if flung:
                fx, fy = [p[0] for p in flung], [100 * p[1] for p in flung]
                ax.scatter(fx, fy, s=30, facecolors="none", edgecolors=colour, label=f"{name}, flung")
        for key, style, label in (("pareto", "-", "envelope"), ("rescored_pareto", "o--", "re-scored")):
            if per.get(key):
                xs, ys = _step(per[key])
                ax.plot(xs, [100 * y for y in ys], style, color=colour, label=f"{name}, {label}", ms=3)
        if per.get("policy"):
            pol = per["policy"]
            ax.plot(pol[1], 100 * pol[0], "*", color=colour, ms=12, mec="k", label=f"{name}, policy")
    ax.set_xlim(0.0, 1.0)
    ax.set_ylim(0.0, 105.0)
    ax.set_xlabel("raw corner-x [m]")
    ax.set_ylabel("height-aware coverage [%]")
    ax.set_title("What the task allows within the Panda limits")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=6, loc="lower left")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path

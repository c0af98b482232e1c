"""How much corner-x a placement clear of the fold border gives up: the policy's own placement, moved.

    python scripts/fold_border.py policies/with-air/full [--move path|goal_x|goal_z]
        [--lengths LO HI] [--envs 64]
        [--shifts 0.02 0 ... | --ramp D_SHORT D_LONG] [--eval-cloths N | --train-lengths]
        [--show-actions] [--sampled K]

For cloths evenly spaced in length (default the short ones, 0.45-0.60 m; the run's material) the run's
deterministic policy acts once on its probe; then its placement is moved by each shift d [m] and run
again on the same probed cloths. ``path`` moves the DMP start and goal x both by d, so the whole path
moves by d (the DMP is translation invariant); ``goal_x`` and ``goal_z`` move the goal alone. Per
shift: mean coverage, the fractions above 80 % and at >= 95 %, corner-x, r_T, and flips (neighbouring
cloths, one flat and one folded). One JSON line per shift: whether a placement clear of the folds
exists near the policy's, and what the paper's reward pays for it against the policy's own. ``--ramp``
moves each cloth by a shift linear in its length, ``--eval-cloths N`` runs the first N held-out eval
cloths (``clothfling eval``'s) and ``--train-lengths`` the run's own training lengths (from its
checkpoint) instead of the even spacing; ``--show-actions`` prints the decoded placements instead,
and ``--sampled K`` adds K rows of the policy's stochastic actions (its mean plus its learned noise,
as PPO trained it; seeded) beside the deterministic one the evaluation runs. A diagnostic of the
policy's action, not a policy: nothing here trains or ships.
"""

import argparse
import dataclasses
import json
import math
from pathlib import Path

import torch

from clothfling.config import EvalCfg
from clothfling.eval.evaluate import heldout_lengths, load_policy
from clothfling.motion.dmp import decode_action
from clothfling.rl.checkpoint import load_config, resolve_checkpoint
from clothfling.task.env import FlingEnv

FLAT, FOLDED = 0.95, 0.80
LENGTH_RANGE = (0.45, 0.70)
"""[m] the cloth lengths' range: --ramp runs its shift linearly from D_SHORT at 0.45 to D_LONG at 0.70."""


def encode(p: torch.Tensor, lo: float, hi: float, zero: float) -> torch.Tensor:
    """Inverse of ``dmp._box``: the raw action entry that decodes to p (E,) [m], p kept inside the box."""
    u = ((p - lo) / (hi - lo)).clamp(1e-6, 1.0 - 1e-6)
    uz = (zero - lo) / (hi - lo)
    return torch.logit(u) - math.log(uz / (1.0 - uz))


MOVES = {"path": ((0, 0), (2, 0)), "goal_x": ((2, 0),), "goal_z": ((3, 1),)}
"""Which action entries a move shifts: (action index, axis 0 = x / 1 = z) of the DMP start (0, 1) and
goal (2, 3)."""


def shifted(actions: torch.Tensor, d: float, dmp, move: str) -> torch.Tensor:
    """actions (E, 55) with the decoded DMP entries of ``move`` moved by d [m] (a float or (E,))."""
    p = decode_action(actions, dmp)
    out = actions.clone()
    for idx, axis in MOVES[move]:
        point, zero = (p.y0, dmp.y0_zero) if idx < 2 else (p.g, dmp.g_zero)
        lo, hi = dmp.x_range if axis == 0 else dmp.z_range
        out[:, idx] = encode(point[:, axis] + d, lo, hi, zero[axis])
    return out


def episode(r) -> dict[str, torch.Tensor]:
    """The per-cloth values a row summarises, from ``env.last``: each (E,)."""
    return {
        "cov": r.coverage_height_aware.double(),
        "corner_x": r.terms["corner_x"].double(),
        "total": r.total.double(),
        "safety": r.safety,
        "scaled": r.time_scale > 1.0,
    }


def row(ep: dict[str, torch.Tensor], shift) -> dict:
    """A shift's summary over cloths sorted by length (``episode`` values, concatenated over batches)."""
    cov = ep["cov"]  # (C,)
    flat, folded = cov >= FLAT, cov < FOLDED
    flips = (flat[:-1] & folded[1:]) | (folded[:-1] & flat[1:])
    return {
        "shift_m": shift,
        "cloths": len(cov),
        "coverage": round(float(cov.mean()), 4),
        "above_80": round(float((cov > FOLDED).double().mean()), 4),
        "flat_95": round(float(flat.double().mean()), 4),
        "corner_x_m": round(float(ep["corner_x"].mean()), 4),
        "r_T": round(float(ep["total"].mean()), 3),
        "flips": int(flips.sum()),
        "safety": int(ep["safety"].sum()),
        "time_scaled": int(ep["scaled"].sum()),
    }


def saved(checkpoint: Path) -> tuple[torch.Tensor, torch.Tensor]:
    """(55,) the policy's action noise (RSL-RL's Gaussian ``distribution.std_param``) and (E,) [m] the
    env's cloth lengths at that iteration (for ``probe_mode = once``, the ones the run trains on)."""
    data = torch.load(checkpoint, weights_only=True)
    return data["actor_state_dict"]["distribution.std_param"], data["clothfling"]["env"]["lengths"]


def show(actions: torch.Tensor, lengths: torch.Tensor, dmp) -> None:
    """One JSON line per cloth: its length and the policy's decoded DMP start, goal [m] and tau [s]."""
    p = decode_action(actions, dmp)
    for i, length in enumerate(lengths.tolist()):
        y0, g = [round(v, 3) for v in p.y0[i].tolist()], [round(v, 3) for v in p.g[i].tolist()]
        line = {"length": round(length, 4), "y0_xz": y0, "g_xz": g, "tau_s": round(float(p.tau[i]), 3)}
        print(json.dumps(line), flush=True)


def runs_of(args, lengths: torch.Tensor) -> list[tuple[object, torch.Tensor, bool]]:
    """(label, per-cloth shift (C,) [m], sampled) per row: each --shifts value or the --ramp line in
    length, then the --sampled draws (unshifted, with the policy's noise)."""
    if args.ramp is None:
        plan = [(d, torch.full_like(lengths, d), False) for d in args.shifts]
    else:
        lo, hi = LENGTH_RANGE
        u = (lengths - lo) / (hi - lo)
        ramp = args.ramp[0] + (args.ramp[1] - args.ramp[0]) * u  # (C,) [m]
        plan = [(f"ramp {args.ramp[0]} .. {args.ramp[1]}", ramp, False)]
    return plan + [(f"sampled {k}", torch.zeros_like(lengths), True) for k in range(args.sampled)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--move", choices=sorted(MOVES), default="path")
    ap.add_argument("--lengths", type=float, nargs=2, default=[0.45, 0.60], metavar=("LO", "HI"))
    ap.add_argument("--shifts", type=float, nargs="+", default=[0.02, 0.0, -0.02, -0.04, -0.06, -0.08])
    ap.add_argument("--ramp", type=float, nargs=2, default=None, metavar=("D_SHORT", "D_LONG"))
    ap.add_argument("--eval-cloths", type=int, default=0, help="the first N held-out eval cloths instead")
    ap.add_argument("--train-lengths", action="store_true", help="the run's own training lengths instead")
    ap.add_argument("--show-actions", action="store_true", help="print the decoded placements and stop")
    ap.add_argument("--sampled", type=int, default=0, help="also K draws of the policy's own action noise")
    args = ap.parse_args()
    cfg = load_config(args.run)
    checkpoint = resolve_checkpoint(args.run)[1]
    std, train_lengths = saved(checkpoint)  # (55,), (E,)
    if args.train_lengths:
        lengths = train_lengths.double().sort().values  # (C,) [m]
    elif args.eval_cloths:
        lengths = heldout_lengths(cfg, EvalCfg(n_cloths=args.eval_cloths)).double().sort().values  # (C,)
    else:
        lengths = torch.linspace(*args.lengths, args.envs, dtype=torch.float64)  # (C,) [m]
    plan = runs_of(args, lengths)
    noise = torch.Generator().manual_seed(0)
    per: list[list[dict]] = [[] for _ in plan]
    for start in range(0, len(lengths), args.envs):
        chunk = lengths[start : start + args.envs]
        env = FlingEnv(dataclasses.replace(cfg.env, num_envs=len(chunk), probe_mode="once"), lengths=chunk)
        policy = load_policy(env, cfg, checkpoint)
        with torch.inference_mode():
            actions = policy(env.get_observations())  # (E, 55)
            if args.show_actions:
                show(actions, chunk, cfg.env.dmp)
                continue
            for k, (_, d, sampled) in enumerate(plan):
                a = actions  # (E, 55)
                if sampled:
                    a = actions + std * torch.randn(actions.shape, generator=noise)
                env.step(shifted(a, d[start : start + args.envs].float(), cfg.env.dmp, args.move))
                per[k].append(episode(env.last))
    if args.show_actions:
        return
    head = {"run": str(args.run), "move": args.move}
    head |= (
        {"train_lengths": True}
        if args.train_lengths
        else {"eval_cloths": args.eval_cloths}
        if args.eval_cloths
        else {"lengths": args.lengths}
    )
    for (label, _, _), eps in zip(plan, per, strict=True):
        ep = {key: torch.cat([e[key] for e in eps]) for key in eps[0]}
        print(json.dumps(head | row(ep, label)), flush=True)


if __name__ == "__main__":
    main()

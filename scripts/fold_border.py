"""How much corner-x a placement clear of the fold border gives up: the policy's own placement, moved.

    python scripts/fold_border.py policies/full [--move path|goal_x|goal_z] [--lengths LO HI] [--envs 64]
        [--shifts 0.02 0 ...]

For cloths evenly spaced in length (default the short ones, 0.45-0.60 m; the run's material) the run's
deterministic policy acts once on its probe; then its placement is moved by each shift d [m] and run
again on the same probed cloths. ``path`` moves the DMP start and goal x both by d, so the whole path
moves by d (the DMP is translation invariant); ``goal_x`` and ``goal_z`` move the goal alone. Per
shift: mean coverage, the fractions above 80 % and at >= 95 %, corner-x, r_T, and flips (neighbouring
cloths, one flat and one folded). One JSON line per shift: whether a placement clear of the folds
exists near the policy's, and what the paper's reward pays for it against the policy's own.
"""

import argparse
import dataclasses
import json
import math
from pathlib import Path

import torch

from clothfling.eval.evaluate import load_policy
from clothfling.motion.dmp import decode_action
from clothfling.rl.checkpoint import load_config, resolve_checkpoint
from clothfling.task.env import FlingEnv

FLAT, FOLDED = 0.95, 0.80


def encode(p: torch.Tensor, lo: float, hi: float, zero: float) -> torch.Tensor:
    """Inverse of ``dmp._box``: the raw action entry that decodes to p (E,) [m], p kept inside the box."""
    u = ((p - lo) / (hi - lo)).clamp(1e-6, 1.0 - 1e-6)
    uz = (zero - lo) / (hi - lo)
    return torch.logit(u) - math.log(uz / (1.0 - uz))


MOVES = {"path": ((0, 0), (2, 0)), "goal_x": ((2, 0),), "goal_z": ((3, 1),)}
"""Which action entries a move shifts: (action index, axis 0 = x / 1 = z) of the DMP start (0, 1) and
goal (2, 3)."""


def shifted(actions: torch.Tensor, d: float, dmp, move: str) -> torch.Tensor:
    """actions (E, 55) with the decoded DMP entries of ``move`` moved by d [m]."""
    p = decode_action(actions, dmp)
    out = actions.clone()
    for idx, axis in MOVES[move]:
        point, zero = (p.y0, dmp.y0_zero) if idx < 2 else (p.g, dmp.g_zero)
        lo, hi = dmp.x_range if axis == 0 else dmp.z_range
        out[:, idx] = encode(point[:, axis] + d, lo, hi, zero[axis])
    return out


def row(env: FlingEnv, d: float) -> dict:
    """The shift's summary over the env's cloths."""
    r = env.last
    cov = r.coverage_height_aware.double()  # (E,)
    flat, folded = cov >= FLAT, cov < FOLDED
    flips = (flat[:-1] & folded[1:]) | (folded[:-1] & flat[1:])  # lengths are sorted
    return {
        "shift_m": d,
        "coverage": round(float(cov.mean()), 4),
        "above_80": round(float((cov > FOLDED).double().mean()), 4),
        "flat_95": round(float(flat.double().mean()), 4),
        "corner_x_m": round(float(r.terms["corner_x"].double().mean()), 4),
        "r_T": round(float(r.total.double().mean()), 3),
        "flips": int(flips.sum()),
        "safety": int(r.safety.sum()),
        "time_scaled": int((r.time_scale > 1.0).sum()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--move", choices=sorted(MOVES), default="path")
    ap.add_argument("--lengths", type=float, nargs=2, default=[0.45, 0.60], metavar=("LO", "HI"))
    ap.add_argument("--shifts", type=float, nargs="+", default=[0.02, 0.0, -0.02, -0.04, -0.06, -0.08])
    args = ap.parse_args()
    cfg = load_config(args.run)
    lengths = torch.linspace(*args.lengths, args.envs, dtype=torch.float64)  # (E,) [m]
    env = FlingEnv(dataclasses.replace(cfg.env, num_envs=args.envs, probe_mode="once"), lengths=lengths)
    policy = load_policy(env, cfg, resolve_checkpoint(args.run)[1])
    with torch.inference_mode():
        actions = policy(env.get_observations())  # (E, 55)
        for d in args.shifts:
            env.step(shifted(actions, d, cfg.env.dmp, args.move))
            head = {"run": str(args.run), "move": args.move, "lengths": args.lengths}
            print(json.dumps(head | row(env, d)), flush=True)


if __name__ == "__main__":
    main()

"""How far one 16-env numba frame of the swing-scene cloth is from this machine's limits (docs/benchmarks.md).

    python scripts/roofline.py --json docs/data/roofline.json [--quick]

Three parts, one JSON (``python scripts/peers_table.py --roofline PATH`` turns it into the docs' table):

- **Hand counts** (``COSTS``): float operations, divider operations (divisions and square roots) and
  bytes of one lane of each kernel of ``sim/xpbd/numba``, read off its source: one projection
  (``simd._project``), the prediction and the ground pass of one particle (``simd._predict``,
  ``simd._ground``), the air force of one triangle (``simd._aero``), and one self-contact pair
  (``push.project_pairs``) for each way it ends. No fast-math anywhere, so every add, multiply and
  division is its own instruction; compares and selects are not counted. Bytes are the loads and
  stores the source issues (float32, int32); the contact pass's scalar accesses also get an upper
  bound in cache lines (each particle array it reads is lane-innermost, one 64-byte line a particle).
- **Times** of each part on block 0 of a 16-env cloth (``folded_cloth``: the swing scene's 0.7 m
  cloth folded in half on the ground, so that the contact pass has pairs), one thread, the block's
  state restored before each round, best of several rounds (as ``scripts/kernel_timings.py``), and
  of the whole frame (``cloth.step``). The contact pass is timed on the pairs of the last frame, its
  mix of outcomes counted on the same state.
- **Ceilings** measured here: the clock (a chain of dependent float adds, ``ADD_LATENCY`` cycles
  each), add+multiply, division and square-root throughput of one core (numba loops over L1-resident
  float32 arrays, no fast-math, as the kernels), one core's triad bandwidth from L1 and from L2, and
  the whole machine's memory bandwidth (a copy and a parallel triad over arrays far beyond L3).

Each part's ``shares`` set what it attains against each ceiling (1.0 = on the roofline); ``bound`` is
the nearest one, or latency where none is above ``LATENCY_BELOW``. No hardware counter checks the hand
counts: ``perf stat -e instructions,cycles`` reports both "not supported" in this VM (no PMU exposed).
Run on a quiet machine: ceilings and parts are measured with whatever else runs.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from numba import njit, prange

from clothfling.bench.host import host_info
from clothfling.bench.scenes import grasp_from_mid, swing_mid
from clothfling.config import ClothCfg, SimCfg
from clothfling.sim import make_cloth
from clothfling.sim.xpbd.numba import frame as cf
from clothfling.sim.xpbd.numba.kernels import EPS_AREA, LANES, aero, constraints
from clothfling.sim.xpbd.numba.push import INSIDE_PUSH, barycentric, project_pairs


@dataclass(frozen=True)
class Cost:
    """One lane of one kernel call, counted from its source."""

    flops: int
    """Float adds, subtracts, multiplies, divisions and square roots."""
    divs: int
    """Of which divisions (the divider unit)."""
    sqrts: int
    """Of which square roots (the same unit)."""
    bytes: int
    """Loads and stores the source issues [B]."""
    lines: int = 0
    """Upper bound of 64-byte cache lines touched (the contact pass's scalar accesses only)."""


COSTS = {
    # d 3, norm 5 + sqrt, wsum 1, den 1, num 3, s 2 (mul, div), corrections 3 x 5, d_lambda 1 (div),
    # lambda 1; loads x_i, x_j (6), w_i, w_j, lambda, rest (4), stores x_i, x_j, lambda (7)
    "projection": Cost(flops=33, divs=2, sqrts=1, bytes=17 * 4),
    # per axis: v decay, f w, + gravity, dt *, + (5), x + dt v (2); loads w, v, x, f (10), stores v, x, xp (9)
    "predict": Cost(flops=21, divs=0, sqrts=0, bytes=19 * 4),
    # tangential move 6, depth 1, slide 5 + sqrt, scale 2 (mul, div), x 4, velocity 3 x 3 (sub, div, add);
    # loads w, x, v, xp (10), stores x, v (6)
    "ground": Cost(flops=28, divs=4, sqrts=1, bytes=16 * 4),
    # edges 6, normal 9, its length 5 + sqrt, mean velocity 9 (3 divisions), speed 5 + sqrt, area 1,
    # unit normal 3 div, v.n 5, cos 1 div, drag 4, lift 5, per axis 7 (2 div), f += 9;
    # loads x, v of 3 vertices (18), f read and written (18)
    "aero": Cost(flops=85, divs=13, sqrts=2, bytes=36 * 4),
    # a contact pair (one env, scalar). Every pair: triangle normal 15, its length 5 + sqrt, side 1 div,
    # scaled normal 3, gap 9; loads 4 particles' x (12) and the pair record (pp, ptri x 3, pside: 5)
    "pair_gap": Cost(flops=34, divs=1, sqrts=1, bytes=17 * 4, lines=12),
    # + barycentric 47 (2 div) when in front of the plane but outside the triangle
    "pair_outside": Cost(flops=81, divs=3, sqrts=1, bytes=17 * 4, lines=12),
    # + push 41 (1 div): loads w of 4 (4), stores 4 x's (12)
    "pair_push": Cost(flops=122, divs=4, sqrts=1, bytes=33 * 4, lines=16),
    # + layer friction 113 (2 div, 1 sqrt), after a push: loads x, x_pred, v of 4 particles (36), w of
    # 4 (4), and reads and writes the 4 x's (24)
    "friction": Cost(flops=113, divs=2, sqrts=1, bytes=64 * 4, lines=24),
}
"""Hand counts per lane (``Cost``); the pair rows are cumulative up to where the pair stops."""

ADD_LATENCY = 3
"""Cycles of a dependent float add on Zen 2/3/4 (AMD's software optimisation guides): the clock
is read off a chain of them."""
FLOPS_PER_CYCLE = {"znver2": 32, "znver3": 32, "znver4": 32}
"""Spec peak float ops a cycle of one core from separate adds and multiplies (how the kernels issue
them), by LLVM host CPU: two 256-bit multiply/FMA pipes and two 256-bit add pipes, 8 float32 lanes
each (Zen 4 runs AVX-512 on the same 256-bit pipes). Other CPUs: no spec peak is claimed."""
SCALAR_LANES = 8
"""float32 lanes of one 256-bit vector instruction: scalar code issues 1 of them (the pipes and the
divider take scalar and vector instructions at the same rate on Zen 2/3/4)."""
FOLD_FRAMES = 30
"""Frames the folded cloth is stepped before the timing (0.25 s: it settles, its pairs are found)."""
LATENCY_BELOW = 0.5
"""A part whose every share is below this is called latency-bound (dependency chains)."""
CACHE_DEFAULT = {1: 32 << 10, 2: 512 << 10, 3: 32 << 20}
"""Data cache sizes [B] per level where sysfs gives none (this host's)."""
CEILING_JIT = {"fastmath": False, "boundscheck": False, "error_model": "numpy"}
"""numba options of the ceiling loops, as the kernels' (``kernels.JIT``): no fast-math, and numpy's
error model, without which every division gets a zero check and a branch and stays scalar."""


@njit(**CEILING_JIT)
def _add_chain(x, y, n):
    for _ in range(n):
        x = x + y
    return x


@njit(**CEILING_JIT)
def _addmul(a, b, reps):
    """reps x (a = a * b + b) over L1-resident a, b: one multiply and one add an element, separate (2
    loads and 1 store an element bound it, as they bound a streaming kernel from L1)."""
    for _ in range(reps):
        for i in range(a.size):
            a[i] = a[i] * b[i] + b[i]


@njit(**CEILING_JIT)
def _div(a, b, reps):
    for _ in range(reps):
        for i in range(a.size):
            a[i] = b[i] / a[i]


@njit(**CEILING_JIT)
def _sqrt(a, reps):
    for _ in range(reps):
        for i in range(a.size):
            a[i] = np.sqrt(a[i])


@njit(**CEILING_JIT)
def _triad_reps(a, b, c, s, reps):
    """One core's triad, reps times over arrays that stay in one cache level."""
    for _ in range(reps):
        for i in range(a.size):
            a[i] = b[i] + s * c[i]


@njit(parallel=True, **CEILING_JIT)
def _triad(a, b, c, s):
    for i in prange(a.size):
        a[i] = b[i] + s * c[i]


@njit(boundscheck=False)
def _pair_outcomes(x, lan, base, count, pp, ptri, pside, thickness):
    """How ``push.project_pairs`` ends each pair of lane ``lan`` on positions x (3, N, LANES): counts
    of (degenerate triangle, behind the gap, outside the triangle, pushed)."""
    out = np.zeros(4, np.int64)
    for m in range(count):
        ip, i0, i1, i2 = pp[m] - base, ptri[m, 0] - base, ptri[m, 1] - base, ptri[m, 2] - base
        p, a, b, c = x[:, ip, lan], x[:, i0, lan], x[:, i1, lan], x[:, i2, lan]
        e, g = b - a, c - a
        n = np.array([e[1] * g[2] - e[2] * g[1], e[2] * g[0] - e[0] * g[2], e[0] * g[1] - e[1] * g[0]])
        n_len = np.sqrt((n * n).sum())
        if not n_len > EPS_AREA:
            out[0] += 1
            continue
        n = n * (pside[m] / n_len)
        if not ((p - a) * n).sum() - thickness < 0.0:
            out[1] += 1
            continue
        u = barycentric(p[0], p[1], p[2], a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2])
        out[3 if (u[0] > INSIDE_PUSH and u[1] > INSIDE_PUSH and u[2] > INSIDE_PUSH) else 2] += 1
    return out


def _best(fn, rounds: int, setup=None) -> float:
    """Fastest of ``rounds`` calls of ``fn`` [s] (one warm-up first), ``setup`` untimed before each."""
    best = float("inf")
    for k in range(rounds + 1):
        if setup is not None:
            setup()
        t = time.perf_counter()
        fn()
        if k:
            best = min(best, time.perf_counter() - t)
    return best


def _cache_sizes() -> dict[int, int]:
    """Data (or unified) cache size per level [B] of core 0, from sysfs."""
    sizes = dict(CACHE_DEFAULT)
    for idx in Path("/sys/devices/system/cpu/cpu0/cache").glob("index*"):
        try:
            if (idx / "type").read_text().strip() == "Instruction":
                continue
            size = (idx / "size").read_text().strip()
            scale = {"K": 1 << 10, "M": 1 << 20}.get(size[-1], 1)
            sizes[int((idx / "level").read_text())] = int(size.rstrip("KM")) * scale
        except (OSError, ValueError):
            continue
    return sizes


def _rate(work: float, fn, rounds: int) -> float:
    """``work`` per second of the fastest call of ``fn``, in units of 1e9."""
    return work / _best(fn, rounds) / 1e9


def ceilings(llvm_cpu: str, quick: bool) -> dict:
    """Clock, per-core compute throughput (spec and measured), triad bandwidth per level."""
    rounds, reps, chain = (2, 2000, 10**7) if quick else (7, 20000, 10**8)
    n = 2048  # 8 KB arrays: L1
    a, b = np.full(n, 0.5, np.float32), np.full(n, 0.5, np.float32)
    c, d = np.full(n, 1.5, np.float32), np.full(n, 1.5, np.float32)
    ghz = ADD_LATENCY * _rate(chain, lambda: _add_chain(np.float32(0.0), np.float32(1e-30), chain), rounds)
    peak = FLOPS_PER_CYCLE.get(llvm_cpu)
    out = {
        "ghz_add_chain": ghz,
        "spec_flops_per_cycle": peak,
        "spec_gflops_per_core": peak * ghz if peak else None,
        "addmul_gflops_per_core": _rate(2 * n * reps, lambda: _addmul(a, b, reps), rounds),
        "div_g_per_s_per_core": _rate(n * reps, lambda: _div(c, b, reps), rounds),
        "sqrt_g_per_s_per_core": _rate(n * reps, lambda: _sqrt(d, reps), rounds),
        "cache_bytes": {str(k): v for k, v in sorted(_cache_sizes().items())},
    }
    s = np.float32(3.0)
    for level, elems in (("l1", 1024), ("l2", 16384)):  # 3 arrays of 4 KB / 64 KB
        x, y, z = (np.ones(elems, np.float32) for _ in range(3))
        k = max(1, reps * n // elems)
        run = lambda x=x, y=y, z=z, k=k: _triad_reps(x, y, z, s, k)  # noqa: E731
        out[f"{level}_triad_gb_per_s_per_core"] = _rate(12 * elems * k, run, rounds)
    big = 1 << (24 if quick else 26)  # float32: 64 / 256 MB an array
    x, y, z = np.ones(big, np.float32), np.ones(big, np.float32), np.ones(big, np.float32)
    out["dram_copy_gb_per_s"] = _rate(2 * 4 * big, lambda: np.copyto(x, y), min(rounds, 5))
    out["dram_triad_gb_per_s"] = _rate(3 * 4 * big, lambda: _triad(x, y, z, s), min(rounds, 5))
    return out


def folded_cloth():
    """16 envs of the swing scene's 0.7 m cloth on the numba path (one thread), folded in half on the
    ground: rows 0..m flat at one thickness, the rows past m laid back over them one thickness higher,
    at rest, released, then stepped ``FOLD_FRAMES``. The swing scene's own landing leaves no layers
    within the pair search's reach (0 pairs), so the contact pass is timed on a fold, as a policy's
    folded landing has (``docs/benchmarks.md``: 92 pairs per env and frame over a random-action episode)."""
    cloth_cfg, sim = ClothCfg(), SimCfg(cpu_impl="numba", cpu_threads=1)
    grasp0 = grasp_from_mid(swing_mid(0.0, LANES), cloth_cfg.width)
    cloth = make_cloth(cloth_cfg, sim, torch.full((LANES,), cloth_cfg.length_max), grasp0)
    cloth.set_grasped(torch.zeros(LANES, 2, dtype=torch.bool))
    rows, cols, th = cloth.rows_max, cloth.cols, cloth_cfg.thickness
    dx, dy = cloth_cfg.width / (cols - 1), cloth_cfg.length_max / (rows - 1)
    m = rows // 2
    r = torch.arange(rows).repeat_interleave(cols)  # (N,) grid row of each particle
    c = torch.arange(cols).repeat(rows)
    folded = r > m
    grid = torch.stack(
        [torch.where(folded, 2 * m - r, r) * dy, c * dx - cloth_cfg.width / 2, th * (1.0 + folded.float())],
        -1,
    )  # (N, 3) [m] world
    cloth.positions()[:, : rows * cols] = grid.float()
    cloth.velocities().zero_()
    for _ in range(FOLD_FRAMES):
        cloth.step(grasp0)
    return cloth, grasp0


def parts(cloth, target, quick: bool) -> dict:
    """Seconds per call of each part of block 0's frame, each call timed alone inside the frame's own
    sequence (``frame.substeps``: per substep air every ``aero_every``, prediction, per iteration a
    sweep and a contact pass, ground), the state restored before each round: best round's mean per
    part. Also the whole frame, and the contact passes' mean pairs by outcome."""
    scratch = [a[0] for a in cloth._scratch]
    x, v, xp, f, w, lam = scratch
    saved = [a.copy() for a in scratch]
    rows, geo, _, _, _, mat = (a[0] for a in cloth._lanes)
    p = cloth._frame_params()
    cols, rows_max, n_max = cloth.cols, int(rows.max()), cloth.n_max
    n_all, dt, n_sub, n_it = rows_max * cols, p.dt, int(p.substeps), int(p.iterations)
    (pp, ptri, pside), count = cloth._views[10], cloth._views[11]  # ``_state_views``
    air = bool(p.k_drag > 0 or p.k_lift > 0)

    def contact():
        for lan in range(LANES):
            if count[lan] > 0:
                project_pairs(x, w, xp, v, lan, lan * n_max, count[lan], pp[lan], ptri[lan], pside[lan],
                              p.thickness, dt, p.mu_self)  # fmt: skip

    calls = {
        "predict": lambda: cf.predict(x, v, xp, f, w, n_all, dt, p.gravity, mat[2], rows, cols),
        "ground": lambda: cf.ground_and_velocity(x, v, xp, w, n_all, dt, p.thickness, mat[3], rows, cols),
        "sweep_first": lambda: constraints(x, w, lam, rows_max, cols, geo, p, 0, rows, mat),
        "sweep_later": lambda: constraints(x, w, lam, rows_max, cols, geo, p, 1, rows, mat),
        "aero": lambda: aero(x, v, f, rows_max, cols, p.k_drag, p.k_lift, rows),
        "contact_pass": contact,
    }
    best = dict.fromkeys(calls, float("inf"))
    ends = np.zeros(4, np.int64)
    for k in range(3 if quick else 8):  # round 0 warms up
        for dst, src in zip(scratch, saved, strict=True):
            np.copyto(dst, src)
        spent, n, ends[:] = dict.fromkeys(calls, 0.0), dict.fromkeys(calls, 0), 0
        for sub in range(n_sub):
            seq = (["aero"] if air and sub % p.aero_every == 0 else []) + ["predict"]
            for it in range(n_it):
                seq += ["sweep_first" if it == 0 else "sweep_later", "contact_pass"]
            for name in seq + ["ground"]:
                if name == "contact_pass":
                    ends += sum(
                        _pair_outcomes(
                            x, lan, lan * n_max, count[lan], pp[lan], ptri[lan], pside[lan], p.thickness
                        )
                        for lan in range(LANES)
                    )
                t = time.perf_counter()
                calls[name]()
                spent[name] += time.perf_counter() - t
                n[name] += 1
        if k:
            best = {name: min(best[name], spent[name] / n[name]) for name in calls if n[name]}
    reps, rounds = (5, 2) if quick else (20, 7)
    out = dict(best)
    out["frame"] = _best(lambda: [cloth.step(target) for _ in range(reps)], rounds) / reps
    passes = n_sub * n_it
    out["pairs"] = {
        k: float(m) / passes for k, m in zip(("degenerate", "gap", "outside", "pushed"), ends, strict=True)
    }
    out["grid"] = {"rows": rows_max, "cols": cols, "lanes": LANES}
    out["sim"] = {
        "substeps": n_sub,
        "iterations": n_it,
        "aero_every": int(p.aero_every),
        "stretch_passes": int(p.stretch_passes),
        "bend_once": int(p.bend_once),
        "air": air,
        "mu_self": float(p.mu_self),
    }
    return out


def _totals(n: float, cost: Cost) -> dict:
    """Totals of ``n`` lane-calls of ``cost``."""
    return {k: n * v for k, v in asdict(cost).items()}


def part_counts(t: dict) -> dict:
    """Hand-count totals per call of each part (flops, divider ops, bytes, working set)."""
    r, c, sim = t["grid"]["rows"], t["grid"]["cols"], t["sim"]
    structural = (r * (c - 1) + (r - 1) * c) * sim["stretch_passes"]
    shear, bend = 2 * (r - 1) * (c - 1), r * (c - 2) + (r - 2) * c
    projections = {"sweep_first": structural + shear + bend, "sweep_later": structural + shear}
    if not sim["bend_once"]:
        projections["sweep_later"] += bend
    row = r * c * 4 * LANES  # bytes of one (N, LANES) float32 array: x is 3 of them, lam 6
    out = {}
    for name, n in projections.items():
        lam_slots = 6 if name == "sweep_first" or not sim["bend_once"] else 4  # bending's 2 slots
        ws = (3 + 1 + lam_slots) * row  # x, w, lam
        out[name] = {"calls": n, **_totals(n * LANES, COSTS["projection"]), "working_set": ws}
    out["predict"] = {"calls": r * c, **_totals(r * c * LANES, COSTS["predict"]), "working_set": 10 * row}
    out["ground"] = {"calls": r * c, **_totals(r * c * LANES, COSTS["ground"]), "working_set": 10 * row}
    if sim["air"]:
        tris = 2 * (r - 1) * (c - 1)
        out["aero"] = {"calls": tris, **_totals(tris * LANES, COSTS["aero"]), "working_set": 9 * row}
    k = t["pairs"]  # a degenerate triangle stops before the gap: counted as a gap miss (upper bound)
    friction = sim["mu_self"] > 0
    pair = {}
    for key in ("flops", "divs", "sqrts", "bytes", "lines"):
        cost = {name: getattr(c, key) for name, c in COSTS.items()}
        pushed = cost["pair_push"] + (cost["friction"] if friction else 0)
        gap = (k["degenerate"] + k["gap"]) * cost["pair_gap"]
        pair[key] = gap + k["outside"] * cost["pair_outside"] + k["pushed"] * pushed
    ws = 10 * row  # x, x_pred, v, w
    out["contact_pass"] = {
        "calls": sum(k.values()),
        **pair,
        "working_set": ws,
        "l2_bytes_upper": 64 * pair["lines"],
    }
    return out


def shares(name: str, n: dict, t_s: float, ceil: dict) -> dict:
    """What part ``name`` attains per second against each ceiling, and the nearest one. The scalar
    contact pass gets 1 / ``SCALAR_LANES`` of the vector ceilings (one lane an instruction), and its
    bandwidth share is an upper bound (``_upper``: not a candidate for the bound)."""
    caches = {int(k): v for k, v in ceil["cache_bytes"].items()}
    level = "l1" if n["working_set"] <= caches[1] else ("l2" if n["working_set"] <= caches[2] else "dram")
    bw = {
        "l1": ceil["l1_triad_gb_per_s_per_core"],
        "l2": ceil["l2_triad_gb_per_s_per_core"],
        "dram": ceil["dram_triad_gb_per_s"],
    }
    upper = "l2_bytes_upper" in n and level != "l1"
    moved = n["l2_bytes_upper"] if upper else n["bytes"]
    lanes = SCALAR_LANES if name == "contact_pass" else 1
    div_s = n["divs"] / ceil["div_g_per_s_per_core"] + n["sqrts"] / ceil["sqrt_g_per_s_per_core"]
    div_s *= lanes / 1e9
    s = {"divider": div_s / t_s}
    s[f"{level}_bandwidth{'_upper' if upper else ''}"] = moved / t_s / (bw[level] * 1e9)
    if ceil["spec_gflops_per_core"]:
        s["flops_spec_peak"] = n["flops"] / t_s / (ceil["spec_gflops_per_core"] / lanes * 1e9)
    candidates = {k: v for k, v in s.items() if not k.endswith("_upper")}
    nearest = max(candidates, key=candidates.get)
    return {
        "level": level,
        "gflops": n["flops"] / t_s / 1e9,
        "gb_per_s": moved / t_s / 1e9,
        "shares": s,
        "bound": nearest if s[nearest] >= LATENCY_BELOW else "latency",
    }


def frame_split(t: dict) -> dict:
    """Seconds of one frame per part: substeps x (predict, ground), sweeps, contact, air, the rest."""
    sim = t["sim"]
    n_sub, n_it = sim["substeps"], sim["iterations"]
    split = {
        "sweeps": n_sub * (t["sweep_first"] + (n_it - 1) * t["sweep_later"]),
        "contact": n_sub * n_it * t["contact_pass"],
        "predict_ground": n_sub * (t["predict"] + t["ground"]),
        "aero": (-(-n_sub // sim["aero_every"]) if sim["air"] else 0) * t.get("aero", 0.0),
    }
    split["rest"] = t["frame"] - sum(split.values())  # pair search, grasp, block copies, guard
    return {"frame_s": t["frame"], **split}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--json", type=Path, required=True, help="write the JSON here (stdout gets Warp's banner)"
    )
    ap.add_argument("--quick", action="store_true", help="a check of the script: short, small, noisy")
    args = ap.parse_args()
    host = host_info()
    cloth, target = folded_cloth()
    t = parts(cloth, target, args.quick)
    ceil = ceilings(host["llvm_cpu"], args.quick)
    counts = part_counts(t)
    out = {
        "host": host,
        "quick": args.quick,
        "costs_per_lane": {k: asdict(v) for k, v in COSTS.items()},
        "ceilings": ceil,
        "seconds": t,
        "parts": {name: {**n, "s": t[name], **shares(name, n, t[name], ceil)} for name, n in counts.items()},
        "frame": frame_split(t),
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=1) + "\n")
    print(f"roofline: wrote {args.json}")


if __name__ == "__main__":
    main()

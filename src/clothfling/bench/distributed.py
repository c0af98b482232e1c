"""``clothfling bench`` section ``distributed``: training throughput on 1 and 2 CPU ranks (torchrun, gloo).

Each rank simulates ``ENVS_PER_RANK`` envs of the ``quick`` preset; the job trains ``ITERATIONS``
iterations and the first (kernel warm-up, parameter broadcast) is dropped. Read from rank 0's
TensorBoard ``perf/collect_s`` and ``perf/update_s`` (rollout and PPO update wall seconds per
iteration; the update includes the gradient all-reduce and the sync check). Whole processes, so the
figures include what a user's job pays. On 2 cores two ranks share the machine with nothing left over:
the figure says what a second rank buys where cores are the limit (docs/distributed.md models GPUs).
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ENVS_PER_RANK = 16
ITERATIONS = 4


def _scalars(tb_dir: Path, tag: str) -> list[float]:
    """All values of one TensorBoard scalar, in step order."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(tb_dir))
    acc.Reload()
    return [e.value for e in sorted(acc.Scalars(tag), key=lambda e: e.step)]


def _job(ranks: int, out: Path, preset: str, envs: int, iterations: int) -> float:
    """Run one torchrun training job; its wall seconds."""
    args = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={ranks}"]
    args += ["-m", "clothfling.cli", "train", "--preset", preset, "--device", "cpu", "--no-progress"]
    args += ["--envs", str(envs), "--iterations", str(iterations), "--out", str(out)]
    env = {k: v for k, v in os.environ.items() if k not in ("RANK", "WORLD_SIZE", "LOCAL_RANK")}
    start = time.perf_counter()
    subprocess.run(args, env=env, check=True, capture_output=True)
    return time.perf_counter() - start


def distributed_section(opts) -> dict:
    """Episodes/s and PPO update seconds per iteration at 1 and 2 ranks of ``ENVS_PER_RANK`` envs."""
    preset, envs, iterations = ("ci", 4, 3) if opts.quick else ("quick", ENVS_PER_RANK, ITERATIONS)
    rows = {}
    with tempfile.TemporaryDirectory(prefix="clothfling-dist-") as tmp:
        for ranks in (1, 2):
            out = Path(tmp) / f"r{ranks}"
            wall = _job(ranks, out, preset, envs, iterations)
            collect = _scalars(out / "tb", "perf/collect_s")[1:]
            update = _scalars(out / "tb", "perf/update_s")[1:]
            per_it = statistics.median(c + u for c, u in zip(collect, update, strict=True))
            rows[str(ranks)] = {
                "envs_per_rank": envs,
                "episodes_per_iteration": ranks * envs,
                "collect_s": statistics.median(collect),
                "update_s": statistics.median(update),
                "episodes_per_s": ranks * envs / per_it,
                "job_wall_s": wall,
            }
    one, two = rows["1"], rows["2"]
    return {
        "preset": preset,
        "iterations": iterations,
        "cores": os.cpu_count(),
        "ranks": rows,
        "speedup_2_vs_1": two["episodes_per_s"] / one["episodes_per_s"],
    }


def distributed_summary(result: dict) -> list[str]:
    """One line per rank count."""
    return [
        f"{n} rank(s) x {r['envs_per_rank']} envs: {r['episodes_per_s']:.2f} episodes/s, "
        f"collect {r['collect_s']:.2f} s, update {r['update_s']:.3f} s per iteration"
        for n, r in result["ranks"].items()
    ] + [f"2 ranks vs 1: {result['speedup_2_vs_1']:.2f}x episodes/s on {result['cores']} cores"]

"""Training on several processes under torchrun: gloo for CPU ranks, NCCL for CUDA ranks, one code path.

Everything that averages stays RSL-RL's: its gradient all-reduce (``PPO.reduce_parameters``), its
parameter broadcast at start, its adaptive-KL all-reduce and its observation normaliser's all-reduce.
What RSL-RL 5.5 does not do is run on the CPU: its ``OnPolicyRunner._configure_multi_gpu`` insists on
``cuda:LOCAL_RANK`` and NCCL. ``Runner`` overrides only that method, so the same collectives run over
gloo on CPU processes (CI tests the whole path with two ranks) and over NCCL on GPUs.

What is ours, per rank: its own cloths (env seed + rank) and sampling noise (seed + rank), CPU
threads so that ranks x threads fit the cores, and its share of a checkpoint: rank 0 writes every
rank's RNG, env and divergence state (gathered at each checkpoint, ~12 kB per env), so a resume
restores each rank exactly. A signal therefore stops a distributed run at its last checkpoint (a
1-process run also saves the last finished iteration). After every update the ranks compare a
digest of their actor and critic (weights and normaliser); a difference stops the run at once
instead of training on silently. A rank that dies closes its gloo/NCCL connections, the others'
next collective fails, and they stop with one line (``RankLost``); the last checkpoint on disk is
whole, since checkpoints are written atomically.
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import json
import os
from pathlib import Path

import torch
import torch.distributed as dist
from rsl_rl.runners import OnPolicyRunner

from clothfling.atomic import atomic_write_text
from clothfling.config import ConfigError, TrainCfg
from clothfling.errors import CheckpointError, RankLost

TIMEOUT_S = 1800
"""How long a collective waits for a rank that is alive but slow (a rank that died fails it at once)."""
RANKS_NAME = "ranks.json"
"""File in a distributed run folder: each rank's env seed, seed, device and CPU threads."""


@dataclasses.dataclass(frozen=True)
class Ranks:
    """Where this process sits in a torchrun job (a single process is rank 0 of 1)."""

    rank: int = 0
    local_rank: int = 0
    world_size: int = 1
    local_world_size: int = 1

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    @property
    def main(self) -> bool:
        return self.rank == 0


def ranks_from_env() -> Ranks:
    """This process's place from torchrun's variables (RANK, LOCAL_RANK, WORLD_SIZE, LOCAL_WORLD_SIZE)."""
    world = int(os.getenv("WORLD_SIZE", "1"))
    return Ranks(
        rank=int(os.getenv("RANK", "0")),
        local_rank=int(os.getenv("LOCAL_RANK", "0")),
        world_size=world,
        local_world_size=int(os.getenv("LOCAL_WORLD_SIZE", str(world))),
    )


def backend_for(device: str) -> str:
    """NCCL between GPUs, gloo between CPU processes."""
    return "nccl" if device.startswith("cuda") else "gloo"


def rank_config(cfg: TrainCfg, ranks: Ranks, cores: int | None = None) -> TrainCfg:
    """The config rank ``ranks.rank`` runs: its own cloth draw and sampling seed, its GPU, or its share of
    the CPU cores (ranks x threads never more than the cores). Rank 0 of 1 runs ``cfg`` unchanged."""
    if not ranks.distributed:
        return cfg
    sim = cfg.env.sim
    if sim.device.startswith("cuda"):
        sim = dataclasses.replace(sim, device=f"cuda:{ranks.local_rank}")
    else:
        share = max(1, (cores or os.cpu_count() or 1) // ranks.local_world_size)
        sim = dataclasses.replace(sim, cpu_threads=min(sim.cpu_threads, share))
    env = dataclasses.replace(cfg.env, seed=cfg.env.seed + ranks.rank, sim=sim)
    return dataclasses.replace(cfg, seed=cfg.seed + ranks.rank, env=env)


def init_process_group(ranks: Ranks, device: str) -> None:
    """Join the job's process group (once), on the backend the device needs."""
    if not ranks.distributed or dist.is_initialized():
        return
    if device.startswith("cuda"):
        if device != f"cuda:{ranks.local_rank}":
            raise ConfigError(
                f"rank {ranks.rank}: device {device} is not cuda:LOCAL_RANK (cuda:{ranks.local_rank})"
            )
        torch.cuda.set_device(ranks.local_rank)
    dist.init_process_group(
        backend=backend_for(device),
        rank=ranks.rank,
        world_size=ranks.world_size,
        timeout=datetime.timedelta(seconds=TIMEOUT_S),
    )


class Runner(OnPolicyRunner):
    """RSL-RL's runner with its multi-process set-up on gloo (CPU) or NCCL (CUDA); nothing else changed."""

    def _configure_multi_gpu(self) -> None:
        ranks = ranks_from_env()
        self.gpu_world_size, self.is_distributed = ranks.world_size, ranks.distributed
        self.gpu_local_rank, self.gpu_global_rank = ranks.local_rank, ranks.rank
        if not ranks.distributed:
            self.cfg["multi_gpu"] = None
            return
        self.cfg["multi_gpu"] = {
            "global_rank": ranks.rank,
            "local_rank": ranks.local_rank,
            "world_size": ranks.world_size,
        }
        init_process_group(ranks, str(self.device))


def write_ranks(out: Path, cfg: TrainCfg, ranks: Ranks) -> None:
    """Record every rank's seeds, device and threads in ``out/ranks.json`` (rank 0 writes)."""
    mine = {
        "rank": ranks.rank,
        "seed": cfg.seed,
        "env_seed": cfg.env.seed,
        "device": cfg.env.sim.device,
        "cpu_threads": cfg.env.sim.cpu_threads,
        "num_envs": cfg.env.num_envs,
    }
    every = gather_to_main(mine, ranks)
    if ranks.main:
        doc = {"world_size": ranks.world_size, "backend": backend_for(cfg.env.sim.device), "ranks": every}
        atomic_write_text(out / RANKS_NAME, json.dumps(doc, indent=2))


def gather_to_main(obj, ranks: Ranks) -> list | None:
    """Every rank's ``obj`` in rank order on rank 0 (None elsewhere); ``[obj]`` when not distributed."""
    if not ranks.distributed:
        return [obj]
    every = [None] * ranks.world_size if ranks.main else None
    collective(dist.gather_object, obj, every, dst=0)
    return every


def collective(fn, *args, **kwargs):
    """A call that runs collectives, whose failure (a rank died or timed out) becomes one ``RankLost``
    line; outside a process group it is a plain call, so a 1-process error keeps its own message."""
    if not dist.is_initialized():
        return fn(*args, **kwargs)
    try:
        return fn(*args, **kwargs)
    except (RuntimeError, dist.DistError) as err:
        first = (str(err).strip().splitlines() or [type(err).__name__])[0]
        raise RankLost(f"another rank stopped or stalled ({first[:160]})") from None


def mean_over_ranks(values: dict[str, float], ranks: Ranks, device) -> dict[str, float]:
    """Each logged mean over all ranks' envs (every rank has as many envs), in one all-reduce."""
    if not ranks.distributed or not values:
        return values
    packed = torch.tensor(list(values.values()), dtype=torch.float64, device=device)
    collective(dist.all_reduce, packed)
    return dict(zip(values, (packed / ranks.world_size).tolist(), strict=True))


def sum_over_ranks(t: torch.Tensor, ranks: Ranks) -> torch.Tensor:
    """A count summed over all ranks."""
    if not ranks.distributed:
        return t
    out = t.clone()
    collective(dist.all_reduce, out)
    return out


def model_digest(alg) -> str:
    """SHA-256 of the actor's and critic's state (weights and normaliser statistics), bit for bit."""
    h = hashlib.sha256()
    for model in (alg.actor, alg.critic):
        for name, tensor in model.state_dict().items():
            h.update(name.encode())
            h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def check_in_sync(alg, ranks: Ranks, it: int) -> None:
    """Stop if the ranks' networks differ after an update (they must be bitwise equal: RSL-RL averages
    the gradients and every rank steps the same optimiser)."""
    if not ranks.distributed:
        return
    digests: list = [None] * ranks.world_size
    collective(dist.all_gather_object, digests, model_digest(alg))
    if len(set(digests)) != 1:
        differ = [r for r, d in enumerate(digests) if d != digests[0]]
        raise RankLost(
            f"iteration {it}: ranks {differ} hold other network weights than rank 0 after the update"
        )


def rank_state(extra: dict, ranks: Ranks, path: Path) -> dict:
    """This rank's RNG, env and divergence state from a checkpoint's ``clothfling`` entry."""
    saved = extra.get("ranks")
    if saved is None:
        if ranks.distributed:
            raise CheckpointError(f"checkpoint {path} is from a 1-process run; resume it without torchrun")
        return extra
    if len(saved) != ranks.world_size:
        raise CheckpointError(
            f"checkpoint {path} was written by {len(saved)} ranks; resume with --nproc_per_node {len(saved)} "
            f"(this job has {ranks.world_size})"
        )
    return extra | saved[ranks.rank]


def with_rank_states(state: dict, ranks: Ranks) -> dict:
    """A checkpoint that holds every rank's own state (gathered to rank 0, which writes it)."""
    if not ranks.distributed:
        return state
    extra = state["clothfling"]
    mine = {k: extra[k] for k in ("rng", "env", "divergence")}
    every = gather_to_main(mine, ranks)
    return state | {"clothfling": extra | {"ranks": every, "world_size": ranks.world_size}}


def leave(ranks: Ranks) -> None:
    """Leave the process group at the end of a run (no-op for one process)."""
    if ranks.distributed and dist.is_initialized():
        dist.destroy_process_group()

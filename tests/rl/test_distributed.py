"""Distributed training on CPU ranks (issue 36): torchrun with gloo, RSL-RL's collectives, our per-rank state.

Two ranks on the ``ci`` preset, as CI's 2 cores allow. The run checks after every update that all ranks
hold bitwise the same actor and critic (``check_in_sync``), so a finished run is that check passed.
"""

import dataclasses
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from clothfling.errors import RankLost
from clothfling.presets import train_preset
from clothfling.rl.checkpoint import load_checkpoint
from clothfling.rl.distributed import Ranks, check_in_sync, rank_config

psutil = pytest.importorskip("psutil")

ITERATIONS = 6


def test_each_rank_gets_its_cloths_seed_device_and_share_of_cores():
    cfg = train_preset("ci")
    assert rank_config(cfg, Ranks()) == cfg
    two = Ranks(rank=1, local_rank=1, world_size=2, local_world_size=2)
    mine = rank_config(cfg, two, cores=2)
    assert (mine.seed, mine.env.seed) == (cfg.seed + 1, cfg.env.seed + 1)
    assert mine.env.sim.device == "cpu" and mine.env.sim.cpu_threads == 1
    sim = dataclasses.replace(cfg.env.sim, device="cuda")
    gpu = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, sim=sim))
    assert rank_config(gpu, two).env.sim.device == "cuda:1"


class _Alg:
    def __init__(self, shift: float):
        torch.manual_seed(0)
        self.actor, self.critic = torch.nn.Linear(3, 2), torch.nn.Linear(3, 1)
        with torch.no_grad():
            self.actor.bias += shift


def _sync_worker(rank: int, init: str, shifts: tuple[float, float], errors) -> None:
    dist.init_process_group("gloo", init_method=init, rank=rank, world_size=2)
    try:
        check_in_sync(_Alg(shifts[rank]), Ranks(rank=rank, local_rank=rank, world_size=2), it=3)
        errors.put((rank, None))
    except RankLost as err:
        errors.put((rank, str(err)))
    finally:
        dist.destroy_process_group()


@pytest.mark.parametrize(("shifts", "fails"), [((0.0, 0.0), False), ((0.0, 1e-7), True)])
def test_sync_check_stops_ranks_whose_weights_differ(tmp_path, shifts, fails):
    ctx = mp.get_context("spawn")
    errors = ctx.Queue()
    init = f"file://{tmp_path / 'rendezvous'}"
    procs = [ctx.Process(target=_sync_worker, args=(r, init, shifts, errors)) for r in range(2)]
    for p in procs:
        p.start()
    got = dict(errors.get(timeout=120) for _ in procs)
    for p in procs:
        p.join(timeout=60)
    assert all((got[r] is not None) == fails for r in range(2)), got
    if fails:
        assert "iteration 3: ranks [1] hold other network weights" in got[0]


def _torchrun(out: Path, *extra: str, nproc: int = 2, wait: bool = True):
    args = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={nproc}"]
    args += ["-m", "clothfling.cli", "train", "--preset", "ci", "--device", "cpu", "--no-progress", *extra]
    env = {k: v for k, v in os.environ.items() if k not in ("RANK", "WORLD_SIZE", "LOCAL_RANK")}
    if not wait:
        return subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    done = subprocess.run(args, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return done


def _weights(run: Path) -> dict[str, torch.Tensor]:
    data = load_checkpoint(run / f"model_{ITERATIONS - 1}.pt", "cpu")
    return {f"{m}.{k}": v for m in ("actor_state_dict", "critic_state_dict") for k, v in data[m].items()}


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.fixture(scope="module")
def two_rank_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist") / "a"
    _torchrun(out, "--iterations", str(ITERATIONS), "--out", str(out))
    return out


def test_two_ranks_are_deterministic_and_use_the_second_ranks_data(two_rank_run, tmp_path):
    again = tmp_path / "again"
    _torchrun(again, "--iterations", str(ITERATIONS), "--out", str(again))
    assert _same(_weights(two_rank_run), _weights(again))
    alone = tmp_path / "alone"
    _torchrun(alone, "--iterations", str(ITERATIONS), "--out", str(alone), nproc=1)
    assert not _same(_weights(two_rank_run), _weights(alone))
    ranks = (two_rank_run / "ranks.json").read_text()
    assert '"world_size": 2' in ranks and '"env_seed": 1' in ranks
    rows = (two_rank_run / "metrics.csv").read_text().splitlines()
    assert rows[1].split(",")[1] == str(2 * 4)  # episodes per iteration summed over ranks: 2 x 4 envs


def test_a_killed_rank_ends_the_job_and_the_resume_is_exact(two_rank_run, tmp_path):
    out = tmp_path / "b"
    job = _torchrun(out, "--iterations", str(ITERATIONS), "--out", str(out), wait=False)
    deadline = time.monotonic() + 300
    while not (out / "model_2.pt").exists():
        assert time.monotonic() < deadline and job.poll() is None, "the job never reached its third iteration"
        time.sleep(0.2)
    workers = [p for p in psutil.Process(job.pid).children(recursive=True) if p.environ().get("RANK") == "1"]
    assert len(workers) == 1
    killed = time.monotonic()
    workers[0].kill()
    _, err = job.communicate(timeout=120)
    assert job.returncode != 0 and time.monotonic() - killed < 60, err[-2000:]
    assert "clothfling: error: rank 0:" in err or "clothfling: SIGTERM" in err, err[-2000:]
    last = max(out.glob("model_*.pt"), key=lambda p: int(p.stem.split("_")[1]))
    load_checkpoint(last, "cpu")  # whole: checkpoints are written atomically
    if int(last.stem.split("_")[1]) < ITERATIONS - 1:
        _torchrun(out, "--resume", str(out))
    assert _same(_weights(two_rank_run), _weights(out))

"""Chaos: SIGKILL real ``clothfling`` commands at random instants and inside file writes, resume after
each kill, and check that nothing is lost (issue 35 item 4).

    python scripts/chaos.py [--jobs train reproduce export] [--kills 12 6 6] [--seed 2026] [--work DIR]

Each job runs once uninterrupted (the reference) and once under chaos, in folders of the same relative
layout (outputs name their paths). Under chaos every command is started in its own process group and,
while planned kills remain, alternately killed

- at a random instant: ``uniform(window)`` seconds after its start, wherever it is, or
- inside a write: after a random delay, when a temporary file of an atomic write appears (polled
  every 0.5 ms, killed 0-3 ms later, drawn); the kill counts as inside a write only if that temporary
  file is still there once the process is dead, i.e. the kill landed before the rename. One that came
  after the rename is a kill all the same (checked, and the run goes on from it) but is not counted
  among the planned kills: the next kill is again a write kill,

and then run again as a user would after a crash (``train --resume DIR`` once config.json exists; the
same ``reproduce`` or ``export`` command). After every kill each file under the job's folder is checked
complete and valid or absent (``chaos_checks.check_tree``); at the end every file equals the reference's
(``chaos_checks.compare_trees``).

A command that finishes before its planned kill (an instant drawn past its end: a faster machine, or a
re-run that reuses what was done), or whose work was all on disk when the kill came (``Step.finished``:
train's last checkpoint; a resume of a finished run is refused as "nothing to train"), is a miss, not a
kill: its folder is put back as the command found it (a copy taken before each planned kill) and the
kill is drawn again, with the window's end cut to 0.8 of the shortest duration seen, so every planned
kill lands on any machine (at most ``MAX_REDRAWS``). The RNG is seeded, so the plan of kills is the same
on every run; where a kill lands depends on the machine's speed.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from chaos_checks import ChaosError, check_tree, compare_trees, temporaries

REPO = Path(__file__).resolve().parent.parent
POLL_S = 0.0005
MAX_LAG_S = 0.003  # [s] a checkpoint's write and fsync take a few ms here
TIMEOUT_S = 900.0
MAX_REDRAWS = 12  # per job: planned kills drawn again after their command finished first
MAX_LATE = 30  # per job: write kills that landed after the rename (drawn again as write kills)

Argv = Callable[[Path], list[str]]
"""A command's arguments after ``clothfling``, given the job's folder (train resumes once it can)."""


@dataclass(frozen=True)
class Step:
    argv: Argv
    window: tuple[float, float]  # [s] after the command's start: its random instants and write delays
    finished: Callable[[Path], bool] = lambda root: False  # its work is all on disk (a kill came late)


@dataclass(frozen=True)
class Job:
    """Commands run in order in one folder; a killed command is run again until it finishes. The kills
    are shared out over the commands (the first ones get the remainder)."""

    name: str
    steps: tuple[Step, ...]
    setup: Callable[[Path], None] = lambda root: None

    def quotas(self, kills: int) -> list[int]:
        n = len(self.steps)
        return [kills // n + (i < kills % n) for i in range(n)]


@dataclass
class Kill:
    step: int
    mode: str  # "instant" or "write"
    at_s: float  # when the SIGKILL was sent, after the command's start
    left: dict[str, int] = field(default_factory=dict)  # temporary files it left: name -> bytes

    @property
    def inside_write(self) -> bool:
        return bool(self.left)


@dataclass
class Report:
    job: str
    kills: list[Kill]
    files_checked: int  # over every check after a kill
    events_cut: int  # TensorBoard files seen with a cut last record (append-only, read up to the cut)
    compared: dict[str, int]
    wall_s: float
    redrawn: int = 0  # planned kills drawn again: their command finished first
    late: list[Kill] = field(default_factory=list)  # write kills after the rename: survived, drawn again

    def line(self) -> str:
        inside = sum(k.inside_write for k in self.kills)
        c = self.compared
        again = f" ({self.redrawn} drawn again: the command had finished)" if self.redrawn else ""
        if self.late:
            again += f" (and {len(self.late)} write kills that came after the rename, drawn again)"
        return (
            f"{self.job}: {len(self.kills)} kills landed{again} ({inside} inside a write); "
            f"{self.files_checked} files checked after kills, all complete and valid; final: {c['files']} "
            f"files, {c['tensors']} tensors, {c['arrays']} arrays and {c['bytes_compared']:,} bytes compared "
            f"with the uninterrupted run, {c['bytes_differing']} bytes differ; wall {self.wall_s:.0f} s"
        )


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "CLOTHFLING_FAULT"}
    env.setdefault("WARP_CACHE_PATH", str(REPO / ".warp_cache"))
    return env


def _launch(args: list[str], root: Path, log) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "clothfling.cli", *args]
    return subprocess.Popen(
        cmd,
        cwd=root,
        env=_env(),
        stdout=log,
        stderr=log,
        start_new_session=True,  # own process group
    )


def _kill(p: subprocess.Popen) -> None:
    """SIGKILL the command's whole process group (an ffmpeg encoder with it)."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(p.pid, signal.SIGKILL)
    p.wait()


def _wait_for_write(p: subprocess.Popen, root: Path, before: set[Path], deadline: float) -> bool:
    """Poll until a new temporary file appears (True) or the command ends (False)."""
    while p.poll() is None:
        if time.monotonic() > deadline:
            raise ChaosError(f"a command ran over {TIMEOUT_S:.0f} s")
        if temporaries(root) - before:
            return True
        time.sleep(POLL_S)
    return False


def _log(root: Path) -> Path:
    """The commands' output, beside the job's folder (not in it: everything in it is checked)."""
    return root.with_name(f"{root.name}.log")


def _snapshot(root: Path) -> Path:
    """A copy of ``root`` as the next command finds it (beside it, not in it), to put back after a miss."""
    snap = root.with_name(f"{root.name}.before")
    shutil.rmtree(snap, ignore_errors=True)
    shutil.copytree(root, snap, symlinks=True)  # copy2: contents and mtimes
    return snap


def _restore(root: Path, snap: Path) -> None:
    shutil.rmtree(root)
    snap.rename(root)


def run_step(
    args: list[str], root: Path, mode: str | None, delay: float, lag: float = 0.0
) -> tuple[int, Kill | None, float]:
    """Run one command, killing it as ``mode`` says (None: let it finish); (exit code, the kill, its
    duration [s]).

    ``lag`` [s]: how long after a temporary file appears a "write" kill is sent, so that kills land at
    different points of a write (before its first byte, mid-bytes, in the fsync)."""
    before = temporaries(root)
    with open(_log(root), "ab") as log:
        log.write(f"\n$ clothfling {' '.join(args)}  [{mode} {delay:.2f} s]\n".encode())
        log.flush()
        t0 = time.monotonic()
        p = _launch(args, root, log)
        try:
            if mode is None:
                return p.wait(timeout=TIMEOUT_S), None, time.monotonic() - t0
            try:
                return p.wait(timeout=delay), None, time.monotonic() - t0  # it ended before the kill
            except subprocess.TimeoutExpired:
                pass
            if mode == "write":
                if not _wait_for_write(p, root, before, t0 + TIMEOUT_S):
                    return p.returncode, None, time.monotonic() - t0
                time.sleep(lag)
            _kill(p)
        finally:
            if p.poll() is None:
                _kill(p)
    at = time.monotonic() - t0
    left = {str(t.relative_to(root)): t.stat().st_size for t in temporaries(root) - before if t.exists()}
    return p.returncode, Kill(-1, mode, at, left), at


def run_job(
    job: Job, root: Path, kills: int, rng: random.Random | None
) -> tuple[list[Kill], int, int, int, list[Kill]]:
    """Run ``job`` in ``root`` with ``kills`` kills (rng None: uninterrupted); (kills, files checked,
    TensorBoard files cut, kills drawn again after a miss, write kills that came after the rename)."""
    root.mkdir(parents=True, exist_ok=True)
    _log(root).unlink(missing_ok=True)
    job.setup(root)
    done: list[Kill] = []
    late: list[Kill] = []  # write kills that landed after the rename
    checked = cut = step = mine = redrawn = 0  # mine: kills landed in this step
    cap = None  # [s] 0.8 of this step's shortest finished duration under a planned kill: a window's end
    quotas = job.quotas(kills)
    while step < len(job.steps):
        todo = rng is not None and mine < quotas[step]
        mode = ("instant", "write")[len(done) % 2] if todo else None
        lo, hi = job.steps[step].window
        window = (lo, hi) if cap is None else (min(lo, cap / 2), min(hi, cap))
        delay, lag = (rng.uniform(*window), rng.uniform(0.0, MAX_LAG_S)) if mode else (0.0, 0.0)
        snap = _snapshot(root) if mode else None
        code, kill, took = run_step(job.steps[step].argv(root), root, mode, delay, lag)
        if kill is not None and code == -signal.SIGKILL:
            kill.step = step
            n, c = check_tree(root)
            checked, cut = checked + n, cut + c
            if job.steps[step].finished(root):  # it came after the work (in the exit): a miss all the same
                code, took = 0, kill.at_s
            else:
                shutil.rmtree(snap)
        if kill is not None and code == -signal.SIGKILL:
            if mode == "write" and not kill.inside_write:  # after the rename: a kill, not a write's
                late.append(kill)
                if len(late) > MAX_LATE:
                    raise ChaosError(f"{job.name}: {len(late)} write kills came after the rename")
                continue
            done.append(kill)
            mine += 1
            continue
        if code != 0:
            tail = _log(root).read_text(errors="replace")[-3000:]
            raise ChaosError(f"{job.name} step {step} exited {code}:\n{tail}")
        if snap is not None:  # it finished before its planned kill: a miss, drawn again from where it began
            redrawn += 1
            if redrawn > MAX_REDRAWS:
                raise ChaosError(f"{job.name} step {step}: {redrawn} planned kills missed (finished first)")
            _restore(root, snap)
            cap = 0.8 * min(took, cap or took)
            continue
        step, mine, cap = step + 1, 0, None
    _log(root).unlink()
    return done, checked, cut, redrawn, late


def chaos(job: Job, work: Path, kills: int, seed: int) -> Report:
    """The job uninterrupted and under ``kills`` kills, compared; raises ChaosError on any loss."""
    t0 = time.monotonic()
    ref, out = work / job.name / "reference", work / job.name / "chaos"
    for folder in (ref, out):
        shutil.rmtree(folder, ignore_errors=True)
    run_job(job, ref, 0, None)
    done, checked, cut, redrawn, late = run_job(job, out, kills, random.Random(seed))
    compared = compare_trees(ref, out)
    return Report(job.name, done, checked, cut, compared, time.monotonic() - t0, redrawn, late)


# -- the jobs ---------------------------------------------------------------------------------------


def train_job(iterations: int = 40, window: tuple[float, float] = (2.0, 16.0)) -> Job:
    """The ``ci`` preset (2 envs, a checkpoint every iteration); resumed with ``--resume``."""

    def argv(root: Path) -> list[str]:
        if (root / "run" / "config.json").is_file():
            return ["train", "--resume", "run", "--no-progress"]
        base = ["train", "--preset", "ci", "--envs", "2", "--seed", "3", "--no-progress"]
        return [*base, "--iterations", str(iterations), "--out", "run"]

    def finished(root: Path) -> bool:  # the last checkpoint, written after its metrics row
        return (root / "run" / f"model_{iterations - 1}.pt").is_file()

    return Job("train", (Step(argv, window, finished),))


def reproduce_job(iterations: int = 4, cloths: int = 2, window: tuple[float, float] = (1.0, 45.0)) -> Job:
    """Train, eval, figures, video and REPORT.md of the ``ci`` preset's full method; re-run as is."""
    args = ["reproduce", "--preset", "ci", "--methods", "full", "--iterations", str(iterations)]
    args += ["--cloths", str(cloths), "--out", "out", "--no-progress", "--showcase", "None"]
    return Job("reproduce", (Step(lambda root: args, window),))


def _trained_run(root: Path) -> None:
    """The run both export folders start from: trained once (uninterrupted), copied into each."""
    src = root.parent / "source"
    if not (src / "run" / "model_1.pt").is_file():
        shutil.rmtree(src, ignore_errors=True)
        run_job(Job("source", train_job(2).steps), src, 0, None)
    shutil.copytree(src / "run", root / "run")


def export_job(cloths: int = 4) -> Job:
    """1 kHz trajectories (NPZ, CSV, report.json) of 4 cloths, then ONNX and TorchScript policies (a
    shorter command: its window ends before it does on a 2-core machine)."""
    trajectories = ["export", "run", "--out", "export", "--cloths", str(cloths), "--batch-envs", "2"]
    trajectories += ["--no-progress", "--allow-violations"]
    policy = ["export-policy", "run", "--onnx", "policy/policy.onnx", "--jit", "policy/policy_jit.pt"]
    steps = (Step(lambda root: trajectories, (1.0, 25.0)), Step(lambda root: policy, (1.0, 6.0)))
    return Job("export", steps, _trained_run)


JOBS = {"train": train_job, "reproduce": reproduce_job, "export": export_job}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", nargs="+", choices=list(JOBS), default=list(JOBS))
    parser.add_argument("--kills", nargs="+", type=int, default=[12, 6, 6], help="per job, in order")
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--work", type=Path, default=Path("/tmp/clothfling-chaos"))
    args = parser.parse_args(argv)
    kills = dict(zip(args.jobs, args.kills + args.kills[-1:] * len(args.jobs), strict=False))
    failed = False
    for name in args.jobs:
        try:
            report = chaos(JOBS[name](), args.work, kills[name], args.seed)
        except ChaosError as err:
            print(f"{name}: FAILED: {err}")
            failed = True
            continue
        print(report.line())
        for k in report.kills:
            where = (
                f"inside a write ({', '.join(f'{n} {b:,} B' for n, b in k.left.items())})" if k.left else ""
            )
            print(f"  step {k.step} {k.mode:7s} at {k.at_s:6.2f} s {where}")
        for k in report.late:
            print(f"  step {k.step} write   at {k.at_s:6.2f} s after the rename (not counted; drawn again)")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

"""Killed runs lose nothing: SIGKILL mid-rollout, mid-update and mid-checkpoint-write, SIGTERM and Ctrl-C,
each followed by a resume, end with every checkpoint and metrics.csv bit-identical to a run never
interrupted (same seed, CPU).

The kills come from ``clothfling.atomic.failpoint`` (``CLOTHFLING_FAULT=<point>@<n>[:SIG]``), so each
lands at an exact moment instead of wherever a timer happens to fall. The CI test makes 3 SIGKILLs and
one SIGINT; the ``slow`` test draws >= 10 kills at random moments (seeded) and adds timer kills.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

ITERATIONS = 4
TRAIN = ["train", "--preset", "ci", "--envs", "2", "--seed", "3", "--no-progress"]


def _cli(args: list[str], fault: str | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "CLOTHFLING_FAULT"}
    if fault:
        env["CLOTHFLING_FAULT"] = fault
    cmd = [sys.executable, "-m", "clothfling.cli", *args]
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)


def _step(out: Path, iterations: int, fault: str | None = None) -> subprocess.CompletedProcess:
    """Start the run, or resume it once its config.json exists (what a user re-runs after a crash)."""
    if (out / "config.json").is_file():
        return _cli(["train", "--resume", str(out), "--no-progress"], fault)
    return _cli([*TRAIN, "--iterations", str(iterations), "--out", str(out)], fault)


def _tensors(obj, prefix="") -> dict[str, torch.Tensor]:
    out = {}
    if torch.is_tensor(obj):
        return {prefix: obj}
    if isinstance(obj, dict):
        for k, v in obj.items():
            out |= _tensors(v, f"{prefix}.{k}")
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            out |= _tensors(v, f"{prefix}[{i}]")
    return out


def _compare(a: Path, b: Path) -> tuple[int, int]:
    """(tensors compared, bytes of metrics.csv that differ); asserts every checkpoint is bit-identical."""
    ca, cb = sorted(p.name for p in a.glob("model_*.pt")), sorted(p.name for p in b.glob("model_*.pt"))
    assert ca == cb
    n = 0
    for name in ca:
        ta = _tensors(torch.load(a / name, weights_only=True))
        tb = _tensors(torch.load(b / name, weights_only=True))
        assert ta.keys() == tb.keys()
        differ = [k for k in ta if not torch.equal(ta[k], tb[k])]
        assert not differ, f"{name}: {len(differ)} of {len(ta)} tensors differ, e.g. {differ[:3]}"
        n += len(ta)
    ma, mb = (a / "metrics.csv").read_bytes(), (b / "metrics.csv").read_bytes()
    lost = abs(len(ma) - len(mb)) + sum(x != y for x, y in zip(ma, mb, strict=False))
    return n, lost


@pytest.fixture(scope="module")
def baseline(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("base") / "run"
    r = _step(out, ITERATIONS)
    assert r.returncode == 0, r.stderr
    return out


def test_kills_and_interrupts_lose_nothing(baseline, tmp_path):
    """3 SIGKILLs (mid-rollout, mid-update, mid-checkpoint-write), then SIGTERM and Ctrl-C, each resumed."""
    out = tmp_path / "run"
    plan = [
        ("rollout@2", -9),
        ("update@3", -9),
        ("write@2", -9),
        ("update@2:SIGTERM", 143),
        ("rollout@1:SIGINT", 130),
    ]
    for fault, code in plan:
        r = _step(out, ITERATIONS, fault)
        assert r.returncode == code, (fault, r.returncode, r.stderr[-2000:])
        if fault.startswith("write"):
            assert list(out.glob(".model_*.pt.*.tmp")), "the kill mid-write leaves its temporary file"
        if code > 0:
            name = signal.Signals(code - 128).name
            assert "Traceback" not in r.stderr and f"{name}: training stopped; final checkpoint" in r.stderr
            last = max(int(p.stem.split("_")[1]) for p in out.glob("model_*.pt"))
            assert len((out / "metrics.csv").read_text().splitlines()) == last + 2  # header + saved rows
    r = _step(out, ITERATIONS)
    assert r.returncode == 0, r.stderr
    tensors, lost = _compare(baseline, out)
    assert tensors > 0 and lost == 0
    assert not list(out.glob(".*.tmp")), "a resume removes the temporary files of killed writes"


@pytest.mark.slow
def test_ten_random_kills_lose_nothing(tmp_path):
    """10 SIGKILLs at random failpoints plus 3 at random wall times, over a 16-iteration run."""
    iterations, rng = 16, random.Random(2026)
    base = tmp_path / "base"
    assert _step(base, iterations).returncode == 0
    out, kills, moments, t0 = tmp_path / "run", 0, [], time.time()
    offset = rng.randrange(3)
    while True:
        if len(moments) < 10:
            point = ("rollout", "update", "write")[(len(moments) + offset) % 3]  # each point >= 3 times
            moment = f"{point}@{rng.randint(1, 8 if point == 'update' else 2)}"
            r = _step(out, iterations, moment)
        elif len(moments) < 13:
            moment = f"timer {rng.uniform(5.0, 25.0):.1f} s"
            r = _timer_kill(out, iterations, float(moment.split()[1]))
        else:
            moment, r = "none", _step(out, iterations)
        assert r.returncode in (0, -9), r.stderr[-2000:]
        moments.append(moment)
        kills += r.returncode == -9
        if r.returncode == 0:
            break
    tensors, lost = _compare(base, out)
    print(
        f"\nkills survived: {kills} of {len(moments) - 1} tries ({', '.join(moments)}); "
        f"tensors compared: {tensors}; metrics.csv bytes lost: {lost}; wall {time.time() - t0:.0f} s"
    )
    assert kills >= 10 and lost == 0


def _timer_kill(out: Path, iterations: int, after_s: float) -> subprocess.CompletedProcess:
    """SIGKILL the run after ``after_s`` seconds of wall time, wherever it is."""
    if (out / "config.json").is_file():
        args = ["train", "--resume", str(out), "--no-progress"]
    else:
        args = [*TRAIN, "--iterations", str(iterations), "--out", str(out)]
    p = subprocess.Popen([sys.executable, "-m", "clothfling.cli", *args], stderr=subprocess.PIPE, text=True)
    try:
        p.wait(timeout=after_s)
    except subprocess.TimeoutExpired:
        p.kill()
    _, err = p.communicate()
    return subprocess.CompletedProcess(args, p.returncode, "", err)

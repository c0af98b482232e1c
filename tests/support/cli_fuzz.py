"""Support for the fuzzed CLI (tests/cli/test_cli_fuzz.py): recording fakes for the heavy work, the path
kinds a command line may name, and a watch on every file the command writes.

The fakes replace only what simulates, renders, exports or talks to a robot; the parsing, the config
building and every check before the work are the real code, so a command line that a user would see
refused is refused here too. ``REACHED`` names the fakes a command reached.
"""

from __future__ import annotations

import os
import queue
import sys
import threading
import types
from pathlib import Path

import numpy as np

REACHED: set[str] = set()
"""The fakes the running command line reached (cleared before each): it got past every check."""


# -- the fakes ------------------------------------------------------------------------------------------


def _row(length: float) -> dict:
    """One cloth's eval row with every field ``summarise`` reads (the physics is not under test)."""
    from clothfling.task.rewards import TERMS

    row = {"length": length, "coverage_height_aware": 0.5, "coverage_projected": 0.9, "flipped": 0.0}
    row |= {"overlap": 1.0, "safety_violation": False, "diverged": False, "total": 1.0}
    return row | {f"{k}_raw": 0.0 for k in TERMS} | {f"{k}_weighted": 0.0 for k in TERMS}


def _loaded(checkpoint: Path | None, cfg) -> None:
    """The real checkpoint read a fake stands in front of (a bad file fails as it would)."""
    from clothfling.rl.checkpoint import load_checkpoint

    if checkpoint is not None:
        load_checkpoint(checkpoint, "cpu", expect=cfg, actor_only=True)


class _Arms:
    """``multiprocessing`` context for replay: each arm process is a thread of an arm that reports the
    trajectory's first sample as its pose and, when told to go, finishes."""

    def Queue(self):  # noqa: N802 (multiprocessing's name)
        return queue.Queue()

    def Process(self, target, args):  # noqa: N802
        _client, host, arm, q, speed, ready, go, out = args

        def run() -> None:
            from clothfling.export.replay import ArmResult

            ready.put((arm, q[0].copy()))
            moving = go.get(timeout=5)
            if moving:
                REACHED.add("replay")
            out.put(ArmResult(host, moving, len(q[:: int(speed)]) if moving else 0, 0, ""))

        return threading.Thread(target=run, daemon=True)


def install_fakes(mp) -> None:
    """Patch the heavy entry points with recording fakes (``mp``: a pytest MonkeyPatch)."""
    import clothfling.bench as bench
    import clothfling.eval.evaluate as ev
    import clothfling.eval.plots as plots
    import clothfling.eval.reproduce as rep
    import clothfling.eval.rerun as rerun
    import clothfling.eval.video as video
    import clothfling.export.policy as policy
    import clothfling.export.replay as replay
    import clothfling.export.run as export_run
    import clothfling.rl.train as rl_train
    from clothfling.atomic import atomic_write_bytes

    def reached(name: str, value=None):
        REACHED.add(name)
        return value

    def fake_train(cfg, out, resume, progress, env_hook, logger, ranks):
        cfg, _, ckpt = rl_train._prepare_in_rank_order(out, cfg, resume, ranks)  # folder checks, config
        return reached("train", ckpt or out / "model_0.pt")

    def fake_rollouts(cfg, lengths, checkpoint, batch, materials):
        return reached("eval", [_row(x) for x in lengths.tolist()])

    def fake_policy_run(cfg, lengths, checkpoint, every):
        import torch

        _loaded(checkpoint, cfg)
        last = types.SimpleNamespace(coverage_height_aware=torch.zeros(len(lengths)))
        return reached("play", types.SimpleNamespace(recording=None, triangles=None, last=last))

    def fake_episodes(cfg, lengths, checkpoint, placement_only, batch):
        _loaded(checkpoint, cfg)
        return reached("export", iter(()))

    def fake_runner(cfg, checkpoint):
        _loaded(checkpoint, cfg)
        jit = types.SimpleNamespace(export_policy_to_jit=lambda folder, name: None)
        return reached("export-policy", jit)

    mp.setattr(rl_train, "_train", fake_train)
    mp.setattr(ev, "rollout_cloths", fake_rollouts)
    mp.setattr(ev, "run_policy", fake_policy_run)
    mp.setattr(video, "render_rollout", lambda recording, robot, out, **kw: out)
    mp.setattr(rerun, "write_rrd", lambda env, path: path)
    mp.setattr(plots, "plot_motion", lambda t, xz, q=None, path="": reached("plot-motion", path))
    mp.setattr(export_run, "_episodes", fake_episodes)
    mp.setattr(policy, "_runner", fake_runner)
    mp.setattr(policy, "_write_via", lambda export, path, onnx_file: atomic_write_bytes(path, b"fake"))
    mp.setattr(bench, "run", lambda opts, json_path=None: reached("bench"))
    mp.setattr(rep, "train_or_resume", lambda cfg, run_dir, progress: reached("reproduce"))
    mp.setattr(rep, "write_report", lambda out, runs, ev_, **kw: reached("report", out / "REPORT.md"))
    mp.setattr(replay, "_pylibfranka", lambda: None)
    mp.setattr(replay, "mp", types.SimpleNamespace(get_context=lambda kind: _Arms()))


# -- path kinds -----------------------------------------------------------------------------------------

KINDS = (
    "missing", "missing-deep", "relative", "file-empty", "file-garbage", "file-json", "file-bad-json",
    "file-bad-utf8", "folder", "folder-full", "under-file", "unreadable-file", "unreadable-folder",
    "symlink-loop", "nonutf8-file", "nonutf8-folder", "nonutf8-missing", "run", "run-no-checkpoint",
    "checkpoint", "policy", "npz-rest", "npz-nan", "npz-shape", "npz-spacing", "npz-pickle", "npy",
)  # fmt: skip
"""What a path on the command line may be. Unreadable ones are chmod 000 (root reads them anyway) and
a symlink to itself (ELOOP for everyone)."""

SUFFIXES = ("", ".json", ".pt", ".npz", ".mp4", ".gif", ".png", ".pdf", ".rrd", ".onnx", ".csv", ".txt")

JSON_TEXTS = (
    "{}",
    '{"env": {"num_envs": 0}}',
    '{"env": {"cloth": {"drag": NaN}}}',
    '{"ppo": {"learning_rate": "fast"}}',
    '{"iterations": 1e400}',
    '{"env": {"bogus": 1}}',
    "[1, 2]",
    '"text"',
    "null",
)


def _ready_pose() -> np.ndarray:
    from clothfling.robot.panda import Q_READY

    return np.array(Q_READY * 2)  # (14,) both arms at Franka's ready pose


def _npz(path: Path, kind: str) -> None:
    t = np.arange(50) * 1e-3  # (T,) [s]
    q = np.tile(_ready_pose(), (50, 1))  # (T, 14) [rad], at rest
    if kind == "npz-nan":
        q[7, 3] = np.nan
    elif kind == "npz-shape":
        q = q[:, :7]
    elif kind == "npz-spacing":
        t = t * 2
    if kind == "npy":  # one bare array, not an archive
        with open(path, "wb") as f:
            np.save(f, q)
        return
    if kind == "npz-pickle":
        np.savez(path, t=t, q=np.array([{"evil": 1}], dtype=object))
    else:
        np.savez(path, t=t, q=q)
    if path.suffix != ".npz":  # np.savez appends .npz; keep the name the command line names
        Path(f"{path}.npz").rename(path)


def _copy_run(src: Path, dest: Path, *names: str) -> None:
    dest.mkdir(parents=True)
    for name in ("config.json", *names):
        (dest / name).write_bytes((src / name).read_bytes())


def make_path(kind: str, suffix: str, variant: int, folder: Path, run: Path) -> str:
    """Create a path of ``kind`` in ``folder`` and return the command-line text naming it (non-UTF-8
    bytes as Python's argv has them: surrogate escapes). ``run``: a good run folder to copy, with
    model_0.pt and the actor-only policy.pt."""
    n = len(list(folder.iterdir()))
    base = folder / f"p{n}{suffix}"
    if kind == "missing":
        return str(base)
    if kind == "missing-deep":
        return str(folder / f"p{n}" / "a" / f"b{suffix}")
    if kind == "relative":
        return f"rel{n}/x{suffix}"
    if kind.startswith("file-"):
        data = {
            "file-empty": b"",
            "file-garbage": bytes(range(256)) * 4,
            "file-json": JSON_TEXTS[variant % len(JSON_TEXTS)].encode(),
            "file-bad-json": b'{"env": ',
            "file-bad-utf8": b'{"seed": "\xff\xfe"}',
        }[kind]
        base.write_bytes(data)
        return str(base)
    if kind in ("folder", "folder-full"):
        base.mkdir()
        if kind == "folder-full":
            (base / "data.txt").write_text("x")
        return str(base)
    if kind == "under-file":
        base.write_text("x")
        return str(base / f"x{suffix}")
    if kind.startswith("unreadable-"):
        if kind == "unreadable-file":
            base.write_text("{}")
        else:
            base.mkdir()
        base.chmod(0)
        return str(base)
    if kind == "symlink-loop":
        base.symlink_to(base.name)
        return str(base)
    if kind.startswith("nonutf8-"):
        raw = os.path.join(os.fsencode(folder), b"caf\xe9\xff%d" % n + os.fsencode(suffix))
        if kind == "nonutf8-file":
            with open(raw, "wb") as f:
                f.write(b"{}")
        elif kind == "nonutf8-folder":
            os.mkdir(raw)
        return os.fsdecode(raw)
    if kind in ("run", "run-no-checkpoint", "policy"):
        _copy_run(run, base, *{"run": ["model_0.pt"], "policy": ["policy.pt"]}.get(kind, []))
        return str(base)
    if kind == "checkpoint":
        _copy_run(run, base, "model_0.pt")
        return str(base / "model_0.pt")
    _npz(base, kind)  # npz-* and npy
    return str(base)


def chmod_back(folder: Path) -> None:
    """Make every chmod-000 path readable again, so the folder can be removed."""
    for root, dirs, files in os.walk(folder):
        for name in dirs + files:
            p = os.path.join(root, name)
            if not os.path.islink(p):
                os.chmod(p, 0o700)
    for root, dirs, _ in os.walk(folder):  # folders that were unreadable are walked on the second pass
        for name in dirs:
            if not os.path.islink(os.path.join(root, name)):
                os.chmod(os.path.join(root, name), 0o700)


# -- the write watch ------------------------------------------------------------------------------------

_WRITE_FLAGS = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_APPEND
_EVENTS = {  # audit event: (indices of the paths it changes, index of its dir_fd or None)
    "os.mkdir": ((0,), 2),
    "os.remove": ((0,), 1),
    "os.rmdir": ((0,), 1),
    "os.rename": ((0, 1), 2),
    "os.chmod": ((0,), 2),
    "os.chown": ((0,), 3),
    "os.utime": ((0,), 3),
    "os.truncate": ((0,), None),
    "os.symlink": ((1,), 2),
    "os.link": ((1,), 3),
    "shutil.rmtree": ((0,), 1),
    "shutil.copyfile": ((1,), None),
    "shutil.move": ((0, 1), None),
}
_WATCH: dict = {"root": None, "outside": []}


def _absolute(path, dir_fd) -> str | None:
    if isinstance(path, int) or path is None:
        return None  # a file descriptor: its opening was seen
    path = os.fsdecode(path)
    if not os.path.isabs(path):
        at_fd = isinstance(dir_fd, int) and dir_fd >= 0  # -1: no dir_fd
        base = os.readlink(f"/proc/self/fd/{dir_fd}") if at_fd else os.getcwd()
        path = os.path.join(base, path)
    return os.path.realpath(path)


def _audit(event: str, args: tuple) -> None:
    if _WATCH["root"] is not None:
        try:
            _check(event, args, _WATCH["root"])
        except Exception as err:  # never an error inside the command: a failed watch fails the case
            _WATCH["outside"].append(f"the watch failed on {event} {args!r}: {err!r}")


def _check(event: str, args: tuple, root: str) -> None:
    if event == "open":
        path, mode, flags = args
        writes = (isinstance(mode, str) and any(c in mode for c in "wax+")) or (flags or 0) & _WRITE_FLAGS
        targets = [_absolute(path, None)] if writes else []
    elif event in _EVENTS:
        where, fd_at = _EVENTS[event]
        dir_fd = args[fd_at] if fd_at is not None and fd_at < len(args) else None
        targets = [_absolute(args[i], dir_fd) for i in where]
        if event == "os.mkdir" and targets[0] and os.path.isdir(targets[0]):
            targets = []  # makedirs on a folder that exists changes nothing
    else:
        return
    for target in targets:
        if target and target != os.devnull and not (target + os.sep).startswith(root + os.sep):
            _WATCH["outside"].append(f"{event} {target}")


sys.addaudithook(_audit)


class watching:  # noqa: N801 (used as a context manager, like open)
    """Record every write, creation, rename or removal outside ``folder`` made inside the block."""

    def __init__(self, folder: Path):
        self.root, self.outside = os.path.realpath(folder), []

    def __enter__(self) -> list[str]:
        _WATCH.update(root=self.root, outside=self.outside)
        return self.outside

    def __exit__(self, *exc) -> None:
        _WATCH["root"] = None

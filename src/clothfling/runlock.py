"""One writer per run folder: a lock file that train, resume and reproduce hold while they write.

``<folder>/.lock`` holds the writer's pid, host and start time; it is created with ``O_CREAT | O_EXCL``,
so of two processes that start at once exactly one gets it. A second writer is refused with one line
naming the holder. A lock left by a process that died (same host, pid gone) is taken over with a
warning; a lock from another host cannot be checked and is refused, saying how to clear it.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import sys
import time
from pathlib import Path

from clothfling.config import ConfigError

LOCK_NAME = ".lock"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True


def _holder(path: Path) -> dict | None:
    """The lock's content, or None if it vanished or is unreadable (a writer between create and write)."""
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _create(path: Path) -> bool:
    """Write our lock if none exists; False if another is there."""
    me = {"pid": os.getpid(), "host": socket.gethostname(), "started": time.strftime("%Y-%m-%dT%H:%M:%S")}
    try:
        fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
    except FileExistsError:
        return False
    with os.fdopen(fd, "w") as f:
        f.write(json.dumps(me))
    return True


def acquire(folder: Path) -> Path:
    """Take ``folder``'s lock (the folder must exist); a ConfigError names a live holder."""
    path = folder / LOCK_NAME
    for _ in range(3):  # a stale lock is removed and the create retried; a race loses cleanly
        if _create(path):
            return path
        held = _holder(path)
        if held is None:
            time.sleep(0.05)
            continue
        pid, host = int(held.get("pid", -1)), str(held.get("host", "?"))
        if host != socket.gethostname():
            raise ConfigError(
                f"{folder} is being written by pid {pid} on host {host} (since {held.get('started')}); "
                f"if that process is gone, delete {path}"
            )
        if _alive(pid):
            raise ConfigError(
                f"{folder} is being written by pid {pid} on this host (since {held.get('started')}); "
                "wait for it to finish or stop it first"
            )
        gone = f"clothfling: warning: {path} was left by pid {pid}, which is gone; taking it over"
        print(gone, file=sys.stderr)
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
    raise ConfigError(f"could not take {path}: another writer keeps creating it")


def release(path: Path) -> None:
    """Drop our lock (only if it is still ours)."""
    held = _holder(path)
    if held is not None and held.get("pid") == os.getpid() and held.get("host") == socket.gethostname():
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


@contextlib.contextmanager
def holding(folder: Path):
    """Hold ``folder``'s lock for the block (created if missing)."""
    folder.mkdir(parents=True, exist_ok=True)
    path = acquire(folder)
    try:
        yield path
    finally:
        release(path)


__all__ = ["LOCK_NAME", "acquire", "holding", "release"]

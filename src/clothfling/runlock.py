"""One writer per run folder: a lock file that train, resume and reproduce hold while they write.

``<folder>/.lock`` holds the writer's pid, host and start time; it is hard-linked into place from a
complete temporary file (which fails if it exists), so of two processes that start at once exactly
one gets it, and a lock is never seen half written. A second writer is refused with one line
naming the holder. A lock left by a process that died (same host, pid gone) is taken over with a
warning; a lock from another host cannot be checked and is refused, saying how to clear it.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import socket
import sys
import tempfile
import time
from pathlib import Path

from clothfling.atomic import remove_temporaries
from clothfling.config import ConfigError

LOCK_NAME = ".lock"
UNREADABLE_STALE_S = 10.0
"""A lock this old that still cannot be read was left by a writer killed while writing it (only where
the filesystem has no hard links, or by an older clothfling): taken over."""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True


def _holder(path: Path) -> dict | None:
    """The lock's content, or None if it vanished or cannot be read (see ``UNREADABLE_STALE_S``)."""
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _age_s(path: Path) -> float:
    try:
        return time.time() - path.stat().st_mtime
    except OSError:
        return 0.0


def _create(path: Path) -> bool:
    """Put our lock in place if none exists; False if another is there.

    The content goes to a temporary file first, which is then hard-linked to the lock's name (the link
    fails if the name exists): the lock appears complete or not at all. Created empty and then written,
    a kill between the two would leave an empty lock that no later writer could read or take over.
    """
    me = {"pid": os.getpid(), "host": socket.gethostname(), "started": time.strftime("%Y-%m-%dT%H:%M:%S")}
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f"{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(json.dumps(me))
        os.link(tmp, path)
    except FileExistsError:
        return False
    except FileNotFoundError:  # the holder, taking over the folder, removed our temporary file
        return False
    except OSError as err:  # a filesystem without hard links: create exclusively, then write
        if err.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP):
            raise
        return _create_exclusive(path, me)
    finally:
        Path(tmp).unlink(missing_ok=True)
    return True


def _create_exclusive(path: Path, me: dict) -> bool:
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
        if held is None and _age_s(path) > UNREADABLE_STALE_S:  # its writer died writing it
            print(
                f"clothfling: warning: {path} is unreadable and {_age_s(path):.0f} s old; taking it over",
                file=sys.stderr,
            )
            with contextlib.suppress(FileNotFoundError):
                path.unlink()
            continue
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
    """Hold ``folder``'s lock for the block (created if missing). The holder owns everything under
    ``folder``: temporary files of atomic writes there were left by killed writers and are removed."""
    folder.mkdir(parents=True, exist_ok=True)
    path = acquire(folder)
    for sub in (folder, *(p for p in folder.rglob("*") if p.is_dir())):
        remove_temporaries(sub)
    try:
        yield path
    finally:
        release(path)


__all__ = ["LOCK_NAME", "acquire", "holding", "release"]
